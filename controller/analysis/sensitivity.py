"""Sensitivity of the slow subsystem to strain-gauge disturbances (paper 1 Sec. VI-E, (60)-(62), App. III).

With ``C'_1 = C'_2 = C'`` and ``D_c0 = omega^2 I``::

    S_phi(s) = Phi_i / D_i = -C'(s) / (s^2 + C'(s) + omega^2)                       (60)
    S_u1(s)  = U_1 / D_1   = (s^2 + omega^2) / omega^2 * S_phi(s)                     (61)
    S_u2(s)  = U_2 / D_2   = Ka cos(theta20* - phi20*) / omega^2 * S_u1(s)            (62)

For ``C'(s) ~ K s^alpha`` at low frequency, ``|S_phi| ~ K w^alpha / omega^2``: a slope of
``20 alpha`` dB/decade (28.8 for the FOC (56), 20 for (59)). The paper's band is
``(pi / (10000 Ts), pi / Ts)`` with ``Ts = 2 ms``. Its lowest decade (0.16-1.6 rad/s) lies below the
[1, 300] rad/s band of the fit (66): the realisation (67) has a slope of only 25.2 dB/decade there
(an Oustaloup filter over [0.1, 3000] rad/s keeps 28.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.analysis.frequency import response_of
from controller.design.attitude import equilibrium_motor_attitude

#: Paper 1 sampling period [s].
PAPER1_TS: float = 2e-3


def paper_band(sample_time: float = PAPER1_TS) -> tuple[float, float]:
    """``(pi / (10000 Ts), pi / Ts)`` [rad/s], the band of paper 1 Fig. 8."""
    return math.pi / (10000.0 * sample_time), math.pi / sample_time


@dataclass(frozen=True)
class Sensitivities:
    """The three sensitivity functions on a frequency grid.

    Attributes
    ----------
    w : numpy.ndarray
        Frequencies [rad/s].
    s_phi, s_u1, s_u2 : numpy.ndarray
        Complex responses of (60), (61), (62).
    """

    w: np.ndarray
    s_phi: np.ndarray
    s_u1: np.ndarray
    s_u2: np.ndarray

    def magnitude_db(self, which: str = "s_phi") -> np.ndarray:
        """``20 log10 |S|`` of ``"s_phi"``, ``"s_u1"`` or ``"s_u2"``."""
        return 20.0 * np.log10(np.abs(getattr(self, which)))


def sensitivities(c_prime: Any, w2: float, w: np.ndarray, *, Ka: float | None = None, Kg: float | None = None,
                  phi20: float = 0.0) -> Sensitivities:
    """Evaluate (60)-(62) on ``w`` [rad/s].

    Parameters
    ----------
    c_prime : callable or control.TransferFunction
        ``C'(s)``.
    w2 : float
        ``omega^2(phi20*)``.
    w : numpy.ndarray
        Frequencies.
    Ka, Kg : float, optional
        Robot constants for (62); without them ``S_u2`` is returned equal to ``S_u1``
        (the factor ``Ka cos(theta20* - phi20*) / omega^2`` is then taken as 1).
    phi20 : float, optional
        Target attitude for (62).
    """
    w = np.asarray(w, dtype=float)
    s = 1j * w
    c = np.asarray(response_of(c_prime)(s), dtype=complex)
    s_phi = -c / (s * s + c + w2)
    s_u1 = (s * s + w2) / w2 * s_phi
    if Ka is not None and Kg is not None:
        th20 = equilibrium_motor_attitude(phi20, Ka, Kg)
        s_u2 = Ka * math.cos(th20 - phi20) / w2 * s_u1
    else:
        s_u2 = s_u1.copy()
    return Sensitivities(w=w, s_phi=s_phi, s_u1=s_u1, s_u2=s_u2)


def low_frequency_slope(c_prime: Any, w2: float, w_lo: float | None = None, decades: float = 1.0,
                        which: str = "s_phi") -> float:
    """Slope [dB/decade] of ``|S|`` between ``w_lo`` and ``w_lo * 10^decades``.

    ``w_lo`` defaults to the lower edge of `paper_band` (0.157 rad/s).
    """
    lo = paper_band()[0] if w_lo is None else w_lo
    w = np.array([lo, lo * 10.0**decades])
    sens = sensitivities(c_prime, w2, w)
    mag = sens.magnitude_db(which)
    return float((mag[1] - mag[0]) / decades)
