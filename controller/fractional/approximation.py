"""Integer-order realisations of the fractional operator ``s^alpha`` over a frequency band.

Three methods (see Monje et al., *Fractional-order Systems and Controls*, 2010, ch. 12):

* `oustaloup`: recursive distribution of ``2N+1`` real zero/pole pairs over ``[w_lo, w_hi]``.
  The fit degrades near the band edges (about 20 deg of phase lost at the edges for a band equal to
  the band of interest, FIELD_NOTES): extend the band one decade or more beyond the band of interest.
* `refined_oustaloup`: Xue-Zhao-Chen's modified Oustaloup filter (an extra second-order factor with
  weights ``b``, ``d``) that improves the fit near the band edges; for ``0 < alpha < 1``. Its extra
  factor has a very slow pole near ``-d alpha / (b w_hi)`` (-1.3e-4 rad/s for alpha = 0.44,
  w_hi = 3000): stable, but it makes Xi's largest real part almost zero.
* `fit_frequency_response` / `fit_fractional_power`: least-squares fit of a rational function to a
  frequency response, the equivalent of MATLAB ``invfreqs`` used by paper 1 for (66). It runs the
  linear equation-error (Levy) solution, Sanathanan-Koerner re-weighting iterations and, by default,
  a final Gauss-Newton (Levenberg-Marquardt) refinement of the log error ``log(F/H)`` (magnitude in
  nepers and phase in radians) -- the quantity a loop-shaping designer cares about. Optional weights
  (e.g. `crossover_weights`) concentrate the accuracy around the crossover ``w_c``.

`PAPER1_EQ66` is paper 1's published third-order fit of ``s^0.44`` over ``[1, 300]`` rad/s; it is
kept as a reference realisation to compare with (its measured errors: 1.97 dB / 6.4 deg over the band,
0.18 dB / 0.95 deg on ``[10, 40]`` rad/s).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

import control
import numpy as np
from scipy.optimize import least_squares

from controller.errors import RealisationError

logger = logging.getLogger(__name__)

#: Paper 1 (66): ``s^0.44 ~ (19.6 s^3 + 2636 s^2 + 4.254e4 s + 3.905e4) / (s^3 + 402.7 s^2 + 1.655e4 s + 6.869e4)``.
PAPER1_EQ66: control.TransferFunction = control.tf([19.6, 2636.0, 4.254e4, 3.905e4],
                                                   [1.0, 402.7, 1.655e4, 6.869e4])


def _check_band(alpha: float, w_lo: float, w_hi: float) -> None:
    if not math.isfinite(alpha):
        raise RealisationError(f"fractional order alpha = {alpha!r} must be finite")
    if not (0.0 < w_lo < w_hi and math.isfinite(w_hi)):
        raise RealisationError(f"frequency band [{w_lo}, {w_hi}] rad/s must satisfy 0 < w_lo < w_hi")


def oustaloup_zpk(alpha: float, w_lo: float, w_hi: float, n: int = 4) -> tuple[np.ndarray, np.ndarray, float]:
    """Zeros, poles and gain of `oustaloup` (the factors themselves, no polynomial)."""
    _check_band(alpha, w_lo, w_hi)
    if n < 0:
        raise RealisationError(f"oustaloup: n = {n} must be >= 0")
    ratio = w_hi / w_lo
    k = np.arange(-n, n + 1)
    zeros = w_lo * ratio ** ((k + n + 0.5 * (1.0 - alpha)) / (2 * n + 1))
    poles = w_lo * ratio ** ((k + n + 0.5 * (1.0 + alpha)) / (2 * n + 1))
    return -zeros.astype(complex), -poles.astype(complex), float(w_hi**alpha)


def oustaloup(alpha: float, w_lo: float, w_hi: float, n: int = 4) -> control.TransferFunction:
    """Oustaloup's recursive approximation of ``s^alpha`` on ``[w_lo, w_hi]``.

    Parameters
    ----------
    alpha : float
        Order; any real (for ``|alpha| >= 1`` prefer approximating the fractional part and
        multiplying by an integer power of ``s``).
    w_lo, w_hi : float
        Approximation band [rad/s]; extend it beyond the band of interest.
    n : int, optional
        ``2 n + 1`` zero/pole pairs (order ``2 n + 1``).

    Returns
    -------
    control.TransferFunction
        Biproper, stable, minimum-phase, gain ``w_hi^alpha`` at high frequency.
    """
    z, p, k = oustaloup_zpk(alpha, w_lo, w_hi, n)
    return control.tf(k * np.real(np.poly(z)), np.real(np.poly(p)))


def refined_oustaloup_zpk(alpha: float, w_lo: float, w_hi: float, n: int = 4, b: float = 10.0,
                          d: float = 9.0) -> tuple[np.ndarray, np.ndarray, float]:
    """Zeros, poles and gain of `refined_oustaloup` (the factors themselves, no polynomial)."""
    _check_band(alpha, w_lo, w_hi)
    if not 0.0 < alpha < 1.0:
        raise RealisationError(
            f"refined Oustaloup needs 0 < alpha < 1 (got {alpha}); approximate s^(alpha - floor(alpha)) "
            "and multiply by s^floor(alpha)")
    zo, po, _ = oustaloup_zpk(alpha, w_lo, w_hi, n)
    # extra factor (d s^2 + b w_hi s) / (d (1 - alpha) s^2 + b w_hi s + d alpha)
    zx = np.array([0.0, -b * w_hi / d], dtype=complex)
    qa, qb, qc = d * (1.0 - alpha), b * w_hi, d * alpha
    disc = qb * qb - 4.0 * qa * qc
    if disc >= 0.0:          # two real roots, computed without cancellation
        r1 = -(qb + math.sqrt(disc)) / (2.0 * qa)
        px = np.array([r1, qc / (qa * r1)], dtype=complex)
    else:
        px = np.roots([qa, qb, qc]).astype(complex)
    zeros = np.concatenate([zo, zx])
    poles = np.concatenate([po, px])
    # The printed gain (d w_hi / b)^alpha leaves a constant offset of 20 alpha log10(d/b) dB with this
    # pole/zero distribution (measured: -0.40 dB for alpha = 0.44); normalise the gain instead so that
    # the magnitude is exact at the geometric centre of the band.
    w_mid = math.sqrt(w_lo * w_hi)
    s = 1j * w_mid
    unit = np.prod(s - zeros) / np.prod(s - poles)
    return zeros, poles, float(w_mid**alpha / abs(unit))


def refined_oustaloup(alpha: float, w_lo: float, w_hi: float, n: int = 4,
                      b: float = 10.0, d: float = 9.0) -> control.TransferFunction:
    """Refined (modified) Oustaloup approximation of ``s^alpha``, ``0 < alpha < 1`` (Xue et al. 2006).

    ``s^alpha ~ K (d s^2 + b w_hi s) / (d (1-alpha) s^2 + b w_hi s + d alpha)
    * prod_k (s + w'_k) / (s + w_k)`` with the Oustaloup zeros ``w'_k`` and poles ``w_k``; the gain
    ``K`` makes the magnitude exact at ``sqrt(w_lo w_hi)`` (see `refined_oustaloup_zpk`).

    Parameters
    ----------
    alpha : float
        Order in (0, 1).
    w_lo, w_hi : float
        Band [rad/s].
    n : int, optional
        ``2 n + 1`` zero/pole pairs (total order ``2 n + 3``).
    b, d : float, optional
        Weights of the refinement factor (the authors' defaults 10 and 9).

    Returns
    -------
    control.TransferFunction
    """
    z, p, k = refined_oustaloup_zpk(alpha, w_lo, w_hi, n, b, d)
    return control.tf(k * np.real(np.poly(z)), np.real(np.poly(p)))


def crossover_weights(w: np.ndarray, w_c: float, peak: float = 10.0, width_decades: float = 0.25) -> np.ndarray:
    """Weights ``1 + (peak-1) exp(-(log10(w/w_c))^2 / (2 width^2))`` that favour the band around ``w_c``."""
    x = np.log10(np.asarray(w, dtype=float) / w_c)
    return 1.0 + (peak - 1.0) * np.exp(-x * x / (2.0 * width_decades**2))


def _levy(s: np.ndarray, H: np.ndarray, nb: int, na: int, wt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Equation-error solution in the scaled variable ``s``: ascending coefficients, ``a`` monic."""
    vb = np.stack([s**i for i in range(nb + 1)], axis=1)
    va = np.stack([s**i for i in range(na)], axis=1)
    sw = np.sqrt(wt)
    m = np.hstack([vb, -H[:, None] * va]) * sw[:, None]
    r = H * s**na * sw
    x, *_ = np.linalg.lstsq(np.vstack([m.real, m.imag]), np.concatenate([r.real, r.imag]), rcond=None)
    return x[: nb + 1], np.concatenate([x[nb + 1:], [1.0]])


def fit_frequency_response(w: np.ndarray, H: np.ndarray, nb: int, na: int, *,
                           weights: np.ndarray | None = None, sk_iterations: int = 20,
                           refine: bool = True) -> control.TransferFunction:
    """Least-squares rational fit ``B(s)/A(s)`` of a frequency response (MATLAB ``invfreqs`` equivalent).

    Parameters
    ----------
    w : numpy.ndarray
        Frequencies [rad/s], positive, increasing.
    H : numpy.ndarray
        Complex response at ``w``.
    nb, na : int
        Numerator and denominator degrees.
    weights : numpy.ndarray, optional
        Non-negative weights per frequency (default: uniform in the relative error).
    sk_iterations : int, optional
        Sanathanan-Koerner re-weightings after the equation-error (Levy) start.
    refine : bool, optional
        Finish with a Levenberg-Marquardt minimisation of ``sum weights |log(F/H)|^2``.

    Returns
    -------
    control.TransferFunction
        Fit with a monic denominator; unstable poles, if any, are reflected into the left
        half-plane (the magnitude is unchanged) and logged.

    Raises
    ------
    RealisationError
        On inconsistent input.
    """
    w = np.asarray(w, dtype=float)
    H = np.asarray(H, dtype=complex)
    if w.ndim != 1 or w.shape != H.shape or w.size < nb + na + 2 or np.any(w <= 0) or np.any(np.diff(w) <= 0):
        raise RealisationError("fit: w must be positive, increasing, the shape of H, and longer than nb + na + 1")
    if np.any(H == 0) or not np.all(np.isfinite(H)):
        raise RealisationError("fit: H must be finite and nonzero at every frequency")
    user_wt = np.ones_like(w) if weights is None else np.asarray(weights, dtype=float)
    if user_wt.shape != w.shape or np.any(user_wt < 0):
        raise RealisationError("fit: weights must be non-negative with the shape of w")
    scale = math.sqrt(w[0] * w[-1])
    s = 1j * w / scale
    base = user_wt / np.abs(H) ** 2          # relative (not absolute) equation error
    bs, as_ = _levy(s, H, nb, na, base)
    for _ in range(sk_iterations):
        a_val = np.abs(np.polyval(as_[::-1], s))
        bs, as_ = _levy(s, H, nb, na, base / (a_val / a_val.mean()) ** 2)
    if refine:
        sw = np.sqrt(user_wt)

        def residual(x: np.ndarray) -> np.ndarray:
            ratio = np.polyval(x[: nb + 1][::-1], s) / np.polyval(np.concatenate([x[nb + 1:], [1.0]])[::-1], s) / H
            r = np.log(ratio) * sw
            return np.concatenate([r.real, r.imag])

        try:
            sol = least_squares(residual, np.concatenate([bs, as_[:-1]]), method="lm")
            if np.all(np.isfinite(sol.x)):
                bs, as_ = sol.x[: nb + 1], np.concatenate([sol.x[nb + 1:], [1.0]])
        except (ValueError, np.linalg.LinAlgError) as exc:  # keep the SK solution
            logger.warning("fit: log-error refinement failed (%s); keeping the Sanathanan-Koerner fit", exc)
    b = bs / scale ** np.arange(nb + 1)
    a = as_ / scale ** np.arange(na + 1)
    b, a = (b / a[-1])[::-1], (a / a[-1])[::-1]
    poles = np.roots(a)
    if np.any(poles.real >= 0):
        logger.warning("fit: reflecting unstable poles %s into the left half-plane", poles[poles.real >= 0])
        a = np.real(np.poly(-np.abs(poles.real) + 1j * poles.imag))
    return control.tf(b, a)


def fit_fractional_power(alpha: float, w_lo: float = 1.0, w_hi: float = 300.0, order: int = 3, *,
                         n_points: int = 200, w_c: float | None = None,
                         peak_weight: float = 10.0) -> control.TransferFunction:
    """Fit ``s^alpha`` by a rational function of the given order on a log grid of ``[w_lo, w_hi]``.

    With ``order = 3``, ``alpha = 0.44`` and the band [1, 300] rad/s this is the counterpart of
    paper 1 (66).

    Parameters
    ----------
    alpha : float
        Fractional order (typically the fractional part of the controller's order).
    w_lo, w_hi : float, optional
        Fit band [rad/s].
    order : int, optional
        Degree of numerator and denominator (biproper fit).
    n_points : int, optional
        Number of log-spaced frequencies.
    w_c : float, optional
        If given, weight the fit around this crossover (`crossover_weights` with ``peak_weight``).
    peak_weight : float, optional
        Peak weight when ``w_c`` is given.

    Returns
    -------
    control.TransferFunction
    """
    _check_band(alpha, w_lo, w_hi)
    w = np.logspace(math.log10(w_lo), math.log10(w_hi), n_points)
    H = (1j * w) ** alpha
    wt = None if w_c is None else crossover_weights(w, w_c, peak=peak_weight)
    return fit_frequency_response(w, H, order, order, weights=wt)


def fractional_power_response(alpha: float) -> Callable[[np.ndarray], np.ndarray]:
    """``s -> s^alpha`` on the principal branch, as a vectorised callable."""
    return lambda s: np.asarray(s, dtype=complex) ** alpha


def approximation_error(tf: control.TransferFunction, alpha: float, w: np.ndarray) -> tuple[float, float]:
    """Max magnitude error [dB] and max phase error [deg] of ``tf`` against ``s^alpha`` over ``w``."""
    w = np.asarray(w, dtype=float)
    ratio = np.asarray(tf(1j * w)).ravel() / (1j * w) ** alpha
    return float(np.max(np.abs(20.0 * np.log10(np.abs(ratio))))), float(np.max(np.abs(np.degrees(np.angle(ratio)))))
