"""Frequency analysis of the outer loop: margins with the crossover above the resonance, Bode/Nyquist data.

The slow loop of paper 1 (52) ``L(s) = C'(s) / ((s^2 + omega^2)(1 + eps s)^2)`` has a resonance at
``omega`` and (for the phase-lead controllers used) two gain crossovers, one below and one above the
resonance (FIELD_NOTES). The design crossover is the one above the resonance; generic margin routines
(e.g. ``control.margin``) may return the other one, so `loop_margins` searches explicitly above a
given frequency. Responses are evaluated from callables ``s -> C'(s)`` so fractional (ideal) and
integer (realised) controllers are treated alike.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import brentq

from controller.errors import AnalysisError

Response = Callable[[Any], Any]


def response_of(controller: Any) -> Response:
    """A vectorised ``s -> value`` callable from a callable or a ``control.TransferFunction``."""
    if hasattr(controller, "num") and hasattr(controller, "den"):
        num = np.asarray(controller.num[0][0], dtype=float)
        den = np.asarray(controller.den[0][0], dtype=float)
        return lambda s: np.polyval(num, np.asarray(s, dtype=complex)) / np.polyval(den, np.asarray(s, dtype=complex))
    if callable(controller):
        return controller
    raise AnalysisError(f"cannot evaluate {controller!r}: give a callable s -> C(s) or a TransferFunction")


def slow_loop(c_prime: Any, w2: float, eps: float = 0.0) -> Response:
    """``s -> L(s) = C'(s) / ((s^2 + w2)(1 + eps s)^2)`` (paper 1 (50) with eps = 0, (52) otherwise)."""
    c = response_of(c_prime)

    def loop(s: Any) -> Any:
        s = np.asarray(s, dtype=complex)
        return c(s) / ((s * s + w2) * (1.0 + eps * s) ** 2)

    return loop


@dataclass(frozen=True)
class LoopMargins:
    """Gain crossover and phase margin of a loop.

    Attributes
    ----------
    w_c : float
        The crossover used: the lowest one above ``w_min`` [rad/s].
    phi_m_deg : float
        Phase margin at ``w_c`` [deg], ``180 + arg L(j w_c)`` wrapped to (-180, 180].
    crossovers : tuple of float
        All gain crossovers found on the search band [rad/s].
    phase_at_deg : float or None
        ``180 + arg L(j w_at)`` at a requested frequency (paper 1 Table III quotes the phase at the
        design ``w_c`` = 20 rad/s, also for the loop without fast dynamics), or None.
    """

    w_c: float
    phi_m_deg: float
    crossovers: tuple[float, ...]
    phase_at_deg: float | None = None


def _margin_deg(value: complex) -> float:
    m = 180.0 + math.degrees(np.angle(value))
    return (m + 180.0) % 360.0 - 180.0 if m > 180.0 else m


def loop_margins(loop: Response, *, w_min: float = 0.0, band: tuple[float, float] = (1e-2, 1e4),
                 n: int = 20000, w_at: float | None = None) -> LoopMargins:
    """Gain crossover above ``w_min`` and its phase margin.

    Parameters
    ----------
    loop : callable
        ``s -> L(s)``.
    w_min : float, optional
        Only crossovers above this frequency are candidates (give the resonance ``omega``).
    band : tuple of float, optional
        Search band [rad/s].
    n : int, optional
        Log grid points; each sign change of ``|L| - 1`` is refined with Brent's method.
    w_at : float, optional
        Also report ``180 + arg L(j w_at)``.

    Returns
    -------
    LoopMargins

    Raises
    ------
    AnalysisError
        If there is no crossover above ``w_min`` on the band.
    """
    w = np.logspace(math.log10(band[0]), math.log10(band[1]), n)
    g = np.log(np.abs(loop(1j * w)))
    idx = np.nonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0)[0]

    def f(x: float) -> float:
        return float(np.log(np.abs(loop(1j * x))))

    crossings = tuple(brentq(f, w[i], w[i + 1], xtol=1e-12, rtol=1e-12) for i in idx)
    above = [x for x in crossings if x > w_min]
    if not above:
        raise AnalysisError(f"no gain crossover above {w_min:.4g} rad/s on [{band[0]}, {band[1]}] rad/s "
                            f"(crossovers found: {[round(x, 4) for x in crossings]})")
    w_c = above[0]
    pm = _margin_deg(complex(loop(1j * w_c)))
    at = None if w_at is None else _margin_deg(complex(loop(1j * w_at)))
    return LoopMargins(w_c=w_c, phi_m_deg=pm, crossovers=crossings, phase_at_deg=at)


@dataclass(frozen=True)
class FrequencyData:
    """Bode / Nyquist data of a response: frequencies, complex values and derived magnitude/phase."""

    w: np.ndarray
    value: np.ndarray
    label: str = ""

    @property
    def magnitude_db(self) -> np.ndarray:
        """``20 log10 |value|``."""
        return 20.0 * np.log10(np.abs(self.value))

    @property
    def phase_deg(self) -> np.ndarray:
        """Unwrapped phase [deg]."""
        return np.degrees(np.unwrap(np.angle(self.value)))


def frequency_data(response: Any, w: np.ndarray, label: str = "") -> FrequencyData:
    """Evaluate ``response`` (callable or TransferFunction) on ``j w``."""
    w = np.asarray(w, dtype=float)
    return FrequencyData(w=w, value=np.asarray(response_of(response)(1j * w), dtype=complex), label=label)
