"""Frequency-warping correction of the bilinear (Tustin) map, fitted per controller and sample time.

The bilinear map ``s = (2/Ts) (z - 1)/(z + 1)`` gives a discrete response that equals the continuous
one at the *warped* frequency: ``H(e^{j w Ts}) = G(j nu)`` with ``nu = (2/Ts) tan(w Ts / 2)``. For a
controller ``C(s)`` with relative degree 1 that costs ``20 log10((w Ts/2) / tan(w Ts/2))`` = -7.8 dB at
0.8 x Nyquist. Feeding Tustin ``G(s) = C(s) R_hat(s)`` instead of ``C(s)``, where ``R_hat`` fits the
*unwarping correction*

    ``R(j nu) = C(j w) / C(j nu)``  for ``w`` in ``[0.01 rad/s, 0.8 pi/Ts]``,

makes ``H(e^{j w Ts}) = C(j nu) R_hat(j nu) ~ C(j w)`` over that band (`fit_warp_correction`).

Structure of ``R_hat`` (``x = s / nu_top``, ``nu_top = (2/Ts) tan(0.4 pi)``, the warped top of the band)::

    R_hat(x) = (1 + a_1 x + ... + a_{m+r} x^{m+r})
               / (prod_i (1 + 2 zeta_i x / w_i + (x / w_i)^2) [(1 + x / p)])

* the denominator has order ``m`` (quadratic factors, one first-order factor when ``m`` is odd) with
  ``zeta_i = ZETA_MIN + exp(.)`` in ``(ZETA_MIN, ZETA_MIN + 10)`` and ``w_i``, ``p`` in `POLE_RANGE`
  through a smooth (sigmoid) map of the parameters: Hurwitz *by construction* for any parameter
  vector, no complex pair damped below `ZETA_MIN` = 0.2 (the fit otherwise parks a near-marginal
  resonance just above the band, whose gain peak near Nyquist falls between frequency points), no
  pole-zero pair escaping to infinity;
* the numerator is free (non-minimum-phase zeros are allowed: ``R_hat`` only shapes the response,
  it is never inverted) and ``R_hat(0) = 1`` exactly, so the DC gain of ``C`` is kept and a zero of
  ``C`` at ``s = 0`` still maps to ``z = 1``;
* ``r`` is the relative degree of ``C``: ``G = C R_hat`` is biproper, so the discrete gain at Nyquist
  ``H(-1) = G(infinity)`` is finite and a fitted quantity (plain Tustin puts ``r`` zeros at
  ``z = -1``; the continuous controller still has ``|C(j pi/Ts)| > 0`` there).

Fit (deterministic: fixed starts, no random numbers)
----------------------------------------------------
Residuals are the log error ``ln(R_hat / R)`` -- magnitude in nepers over ``ln(10) BOUND_DB / 20``
and phase in radians over ``BOUND_DEG`` in radians, so 1.0 is "at the bound" -- on the band (400
frequencies, log-spaced plus linear over the top of the band), and the log gain ratio
``ln |H / C|`` over ``ln NYQUIST_GAIN_LIMIT`` above it, from 0.8 x Nyquist to Nyquist (60 warped
frequencies log-spaced over three decades, and Nyquist itself from the leading coefficients). The
Jacobian is analytic.

1. order ``m = 3`` from one of `START_DENOMINATORS` (fixed denominators on the ``x`` scale); the
   numerator is the linear least-squares solution of the relative error for that denominator; then
   Levenberg-Marquardt on all residuals;
2. minimax refinement: least squares on ``|r_i|^{p/2}`` for ``p`` in `PNORM_STAGES` (an ``L_p`` norm
   approaching the maximum), only the upper side of the Nyquist ratio penalised;
3. order ``m + 2`` by continuation: the order-``m`` fit times a cancelling quadratic from
   `CONTINUATION_PAIRS` (same factor in numerator and denominator, so it starts at the order-``m``
   error), refined as in 1-2;
4. the next start is tried only while the best largest normalised error exceeds `ACCEPT_ERROR`.

The candidate with the smallest largest normalised error wins (`WarpCorrection.max_error`); a fit
takes 0.2-2 s of CPU per (controller, Ts) (measured on paper 1's controllers) and is cached in the process (`functools.lru_cache`).
The minimax balances the band errors against the Nyquist ratio: with the ratio capped at 2 the
band errors of paper 1's controllers end at 0.55-0.88 of the bounds, one more pole pair (``m = 7``)
gains about 1 %. Whether the discrete controller meets the bounds is decided afterwards on the
discrete response itself (`controller.fractional.discretisation.check_discretisation`), never on
the fit figures.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from controller.errors import RealisationError

logger = logging.getLogger(__name__)

__all__ = ["NYQUIST_GAIN_LIMIT", "WarpCorrection", "corrected_zpk", "fit_warp_correction"]

Zpk = tuple[np.ndarray, np.ndarray, float]

#: Largest accepted ``|H(e^{j w Ts})| / |C(j w)|`` on ``[0.8, 1] x Nyquist`` (above the checked band):
#: chosen before fitting as a "small multiple" (6 dB) that keeps the discrete gain, and the noise it
#: passes, bounded where the response is not matched.
NYQUIST_GAIN_LIMIT: float = 2.0
#: Denominator starts of order 3 on the ``x = s / nu_top`` scale: (w_n, zeta, first-order pole).
START_DENOMINATORS: tuple[tuple[float, float, float], ...] = ((1.5, 0.5, 2.25), (1.5, 0.9, 2.25),
                                                              (3.0, 0.5, 4.5), (3.0, 0.9, 4.5))
#: Exponents ``p`` of the successive ``L_p`` stages of the minimax refinement.
PNORM_STAGES: tuple[float, ...] = (8.0, 32.0)
#: Cancelling quadratic factors ``(w_n, zeta)`` (``x`` units) that start each higher order.
CONTINUATION_PAIRS: tuple[tuple[float, float], ...] = ((1.5, 0.7), (4.0, 0.7))
#: A candidate this good (largest normalised error) ends the search; the next starts are tried otherwise.
ACCEPT_ERROR: float = 0.85
#: Orders of the denominator tried (continuation from the first).
ORDERS: tuple[int, ...] = (3, 5)
#: Smallest damping ratio of a complex pole pair of ``R_hat`` (no near-marginal resonances).
ZETA_MIN: float = 0.2
#: Range of the natural frequencies and of the real pole of ``R_hat`` in ``x = s / nu_top`` units (a smooth
#: transform keeps them inside: no degenerate pole-zero pair at infinity).
POLE_RANGE: tuple[float, float] = (0.05, 100.0)
#: Function evaluations per least-squares stage.
MAX_NFEV: int = 200


@dataclass(frozen=True)
class WarpCorrection:
    """A fitted correction ``R_hat(s)`` and the figures of its fit.

    Attributes
    ----------
    zeros, poles : numpy.ndarray
        Of ``R_hat`` in ``s`` [rad/s] (poles in the open left half-plane).
    gain : float
        ``k`` of ``k prod(s - z)/prod(s - p)``, set so that ``R_hat(0) = 1``.
    sample_time : float
        Ts [s] the correction is for.
    order : int
        Denominator order ``m``.
    max_error : float
        Largest normalised error of the fit on its grid (1.0 = at a bound: 0.5 dB, 3 deg, or the
        Nyquist gain ratio at `NYQUIST_GAIN_LIMIT`).
    band_error : float
        Largest normalised magnitude/phase error on ``[0.01, 0.8 pi/Ts]`` (fit grid).
    nyquist_ratio : float
        Largest ``|H| / |C|`` on ``[0.8, 1] x Nyquist`` (fit grid, Nyquist included).
    """

    zeros: np.ndarray
    poles: np.ndarray
    gain: float
    sample_time: float
    order: int
    max_error: float
    band_error: float
    nyquist_ratio: float

    @property
    def zpk(self) -> Zpk:
        """``(zeros, poles, gain)`` of ``R_hat``."""
        return self.zeros, self.poles, self.gain

    def summary(self) -> dict[str, float | int]:
        """Plain-data figures of the fit."""
        return {"order": self.order, "fit_max_error": self.max_error, "fit_band_error": self.band_error,
                "fit_nyquist_ratio": self.nyquist_ratio}


def _squash(q: float, lo: float, hi: float) -> tuple[float, float]:
    """``v = exp(lo + (hi - lo) sigmoid(q))`` in ``(e^lo, e^hi)`` and ``d ln v / d q``."""
    sg = 0.5 * (1.0 + math.tanh(0.5 * q))
    return math.exp(lo + (hi - lo) * sg), (hi - lo) * sg * (1.0 - sg)


def _unsquash(v: float, lo: float, hi: float) -> float:
    u = min(max((math.log(v) - lo) / (hi - lo), 1e-6), 1.0 - 1e-6)
    return math.log(u / (1.0 - u))


_W_LO, _W_HI = math.log(POLE_RANGE[0]), math.log(POLE_RANGE[1])
_Z_LO, _Z_HI = math.log(1e-4), math.log(10.0)


def _den_values(q: np.ndarray, m: int) -> tuple[list, list, float, list, list, float]:
    """Damping ratios, natural frequencies and real pole (``x`` units) of the denominator, with the
    derivatives ``d zeta / d q``, ``d ln w_n / d q`` and ``d ln pole / d q``."""
    zetas, wns, dz, dw = [], [], [], []
    for i in range(m // 2):
        ze, dze = _squash(q[2 * i], _Z_LO, _Z_HI)
        wn, dwn = _squash(q[2 * i + 1], _W_LO, _W_HI)
        zetas.append(ZETA_MIN + ze)
        dz.append(ze * dze)
        wns.append(wn)
        dw.append(dwn)
    pole, dp = _squash(q[-1], _W_LO, _W_HI) if m % 2 else (math.inf, 0.0)
    return zetas, wns, pole, dz, dw, dp


def _response(zpk: Zpk, s: np.ndarray) -> np.ndarray:
    z, p, k = zpk
    out = np.full(s.shape, complex(k))
    for zi in z:
        out = out * (s - zi)
    for pi in p:
        out = out / (s - pi)
    return out


class _Problem:
    """Residuals and Jacobian of the fit of ``R_hat`` for one (controller, Ts)."""

    def __init__(self, zpk: Zpk, ts: float, n_log: int = 240, n_lin: int = 160, n_ext: int = 60) -> None:
        from controller.fractional.discretisation import (BOUND_DB, BOUND_DEG, REPORT_NYQUIST_FRACTION, W_LOW)

        z, p, k = zpk
        self.r = len(p) - len(z)
        if self.r < 0:
            raise RealisationError("warp correction: improper controller")
        if k == 0.0 or not math.isfinite(k):
            raise RealisationError(f"warp correction: controller gain {k!r} must be finite and nonzero")
        nyq = math.pi / ts
        top = REPORT_NYQUIST_FRACTION * nyq
        w = np.unique(np.r_[np.logspace(math.log10(W_LOW), math.log10(top), n_log),
                            np.linspace(0.1 * nyq, top, n_lin)])
        self.s0 = 2.0 / ts * math.tan(REPORT_NYQUIST_FRACTION * math.pi / 2.0)
        # above the band: warped frequencies log-spaced from nu_top to 1000 nu_top (w -> Nyquist)
        nue = self.s0 * np.logspace(0.0, 3.0, n_ext + 1)[1:]
        we = 2.0 / ts * np.arctan(nue * ts / 2.0)
        nu = 2.0 / ts * np.tan(w * ts / 2.0)
        self.x, self.xe = 1j * nu / self.s0, 1j * nue / self.s0
        self.R = _response(zpk, 1j * w) / _response(zpk, 1j * nu)
        self.Re = _response(zpk, 1j * we) / _response(zpk, 1j * nue)
        if not (np.all(np.isfinite(self.R)) and np.all(self.R != 0) and np.all(np.isfinite(self.Re))):
            raise RealisationError("warp correction: the controller has a zero or pole on the imaginary axis "
                                   "inside the band")
        # H(-1) = G(inf) = k lead(N)/lead(D) s0^-r: log of |k| s0^-r / |C(j pi/Ts)| is the constant part
        self.nyq_const = math.log(abs(k)) - self.r * math.log(self.s0) - math.log(
            abs(_response(zpk, np.array([1j * nyq]))[0]))
        self.s_mag = math.log(10.0) * BOUND_DB / 20.0
        self.s_ph = math.radians(BOUND_DEG)
        self.s_nyq = math.log(NYQUIST_GAIN_LIMIT)
        self.nb = len(w)
        self._last: tuple | None = None

    # parameter layout: numerator a_1..a_{m+r}, then (q1, q2) per quadratic, then q of the first-order factor
    def n_num(self, m: int) -> int:
        return m + self.r

    def _factors(self, p: np.ndarray, m: int, x: np.ndarray) -> tuple[np.ndarray, list, list]:
        """``N(x)``, the denominator factors and the parameter derivatives of their ``-log``."""
        nn = self.n_num(m)
        N = np.polyval(np.r_[p[:nn][::-1], 1.0], x)
        zetas, wns, pole, dz, dw, dp = _den_values(p[nn:], m)
        dens, ders = [], []
        for zeta, wn, dze, dwn in zip(zetas, wns, dz, dw):
            u = x / wn
            Q = 1.0 + 2.0 * zeta * u + u * u
            dens.append(Q)
            ders += [-2.0 * u * dze / Q, (2.0 * zeta * u + 2.0 * u * u) * dwn / Q]
        if m % 2:
            L = 1.0 + x / pole
            dens.append(L)
            ders.append((x / pole) * dp / L)
        return N, dens, ders

    def log_error(self, p: np.ndarray, m: int, x: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``ln(R_hat / R)`` at ``x`` and its Jacobian (complex, one column per parameter)."""
        N, dens, ders = self._factors(p, m, x)
        D = np.ones_like(x)
        for f in dens:
            D = D * f
        e = np.log(N / (D * R))
        nn = self.n_num(m)
        J = np.empty((len(x), len(p)), dtype=complex)
        for i in range(nn):
            J[:, i] = x ** (i + 1) / N
        for j, d in enumerate(ders):
            J[:, nn + j] = d
        return e, J

    def nyquist(self, p: np.ndarray, m: int) -> tuple[float, np.ndarray]:
        """``ln |H(-1) / C(j pi/Ts)|`` (from the leading coefficients) and its gradient."""
        nn = self.n_num(m)
        lead = p[nn - 1] if nn else 1.0
        _, wns, pole, _, dw, dp = _den_values(p[nn:], m)
        # leading coefficient of the denominator: prod 1/w_n^2 (x 1/pole)
        log_lead_d = -2.0 * sum(math.log(w) for w in wns) - (math.log(pole) if m % 2 else 0.0)
        val = self.nyq_const + math.log(max(abs(lead), 1e-300)) - log_lead_d
        g = np.zeros(len(p))
        if nn:
            g[nn - 1] = 1.0 / lead if lead != 0 else 0.0
        for i, d in enumerate(dw):
            g[nn + 2 * i + 1] = 2.0 * d
        if m % 2:
            g[-1] = dp
        return val, g

    def residuals(self, p: np.ndarray, m: int, one_sided: bool) -> tuple[np.ndarray, np.ndarray]:
        """Normalised residuals (1.0 = at a bound) and Jacobian (the last evaluation is memoised)."""
        key = (p.tobytes(), m, one_sided)
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        out = self._residuals(p, m, one_sided)
        self._last = (key, out)
        return out

    def _residuals(self, p: np.ndarray, m: int, one_sided: bool) -> tuple[np.ndarray, np.ndarray]:
        e, J = self.log_error(p, m, self.x, self.R)
        ee, Je = self.log_error(p, m, self.xe, self.Re)
        vn, gn = self.nyquist(p, m)
        ext = np.r_[ee.real, vn] / self.s_nyq
        Jext = np.vstack([Je.real, gn[None, :]]) / self.s_nyq
        if one_sided:
            neg = ext < 0.0
            ext = np.where(neg, 0.0, ext)
            Jext[neg, :] = 0.0
        r = np.r_[e.real / self.s_mag, e.imag / self.s_ph, ext]
        Jr = np.vstack([J.real / self.s_mag, J.imag / self.s_ph, Jext])
        return r, Jr

    def figures(self, p: np.ndarray, m: int) -> tuple[float, float, float]:
        """``(max normalised error, band error, Nyquist gain ratio)`` on the fit grid."""
        r, _ = self.residuals(p, m, one_sided=False)
        band = float(np.max(np.abs(r[:2 * self.nb])))
        ext = r[2 * self.nb:]
        return max(band, float(np.max(ext))), band, float(math.exp(np.max(ext) * self.s_nyq))

    def linear_numerator(self, q: np.ndarray, m: int) -> np.ndarray:
        """Numerator minimising the relative error for a fixed denominator (linear least squares)."""
        xa, Ra = np.r_[self.x, self.xe], np.r_[self.R, self.Re]
        wt = np.r_[np.full(len(self.x), 1.0 / self.s_mag), np.full(len(self.xe), 1.0 / self.s_nyq)]
        p0 = np.r_[np.zeros(self.n_num(m)), q]
        _, dens, _ = self._factors(p0, m, xa)
        D = np.ones_like(xa)
        for f in dens:
            D = D * f
        sc = wt / np.abs(Ra * D)
        A = np.array([xa ** (i + 1) for i in range(self.n_num(m))]).T * sc[:, None]
        b = (Ra * D - 1.0) * sc
        sol = np.linalg.lstsq(np.r_[A.real, A.imag], np.r_[b.real, b.imag], rcond=None)[0]
        return np.r_[sol, q]


def _refine(prob: _Problem, p: np.ndarray, m: int, minimax: bool = True) -> np.ndarray:
    """Least squares, then (``minimax``) the ``L_p`` stages of the minimax refinement."""

    def f2(v: np.ndarray) -> np.ndarray:
        return prob.residuals(v, m, one_sided=False)[0]

    def j2(v: np.ndarray) -> np.ndarray:
        return prob.residuals(v, m, one_sided=False)[1]

    with np.errstate(all="ignore"):
        try:
            p = least_squares(f2, p, jac=j2, method="lm", max_nfev=MAX_NFEV).x
        except (ValueError, np.linalg.LinAlgError):
            return p
        for ex in PNORM_STAGES if minimax else ():
            scale = max(float(np.max(np.abs(prob.residuals(p, m, one_sided=True)[0]))), 1e-6)
            h = ex / 2.0 - 1.0

            def fp(v: np.ndarray, scale: float = scale, h: float = h) -> np.ndarray:
                r = prob.residuals(v, m, one_sided=True)[0] / scale
                return r * np.abs(r) ** h

            def jp(v: np.ndarray, scale: float = scale, h: float = h) -> np.ndarray:
                r, J = prob.residuals(v, m, one_sided=True)
                r = r / scale
                return ((h + 1.0) * np.abs(r) ** h / scale)[:, None] * J

            try:
                cand = least_squares(fp, p, jac=jp, method="lm", max_nfev=MAX_NFEV).x
            except (ValueError, np.linalg.LinAlgError):
                break
            if np.all(np.isfinite(cand)) and prob.figures(cand, m)[0] <= prob.figures(p, m)[0]:
                p = cand
    return p


def _quad_q(wn: float, zeta: float) -> list[float]:
    return [_unsquash(max(zeta - ZETA_MIN, 1e-4), _Z_LO, _Z_HI), _unsquash(wn, _W_LO, _W_HI)]


def _add_pair(prob: _Problem, p: np.ndarray, m: int, wn: float, zeta: float) -> np.ndarray:
    """Order ``m + 2`` parameters equal in response to ``p``: a quadratic factor in numerator and denominator."""
    nn = prob.n_num(m)
    quad = np.array([1.0, 2.0 * zeta / wn, 1.0 / wn**2])
    num = np.convolve(np.r_[1.0, p[:nn]], quad)
    q = p[nn:]
    nq = m // 2
    new_q = np.r_[q[:2 * nq], _quad_q(wn, zeta), q[2 * nq:]]
    return np.r_[num[1:], new_q]


def _to_zpk(prob: _Problem, p: np.ndarray, m: int) -> Zpk:
    nn = prob.n_num(m)
    num = np.r_[1.0, p[:nn]]
    zetas, wns, pole, _, _, _ = _den_values(p[nn:], m)
    den_roots: list[complex] = []
    for zeta, wn in zip(zetas, wns):
        den_roots += list(np.roots([1.0, 2.0 * zeta * wn, wn * wn]))
    if m % 2:
        den_roots.append(-pole)
    z = np.asarray(np.roots(num[::-1]) if nn else np.zeros(0), dtype=complex) * prob.s0
    poles = np.asarray(den_roots, dtype=complex) * prob.s0
    # gain from R_hat(0) = 1 exactly (prod(-p) / prod(-z)), the leading coefficients follow
    k = float(np.real(np.prod(-poles) / np.prod(-z)))
    return z, poles, k


def _fit(zpk: Zpk, ts: float) -> WarpCorrection:
    """The search of the module docstring (uncached)."""
    prob = _Problem(zpk, ts)
    best: tuple[float, np.ndarray, int] | None = None
    m0 = ORDERS[0]
    for wn, zeta, pole in START_DENOMINATORS:
        q = np.array(_quad_q(wn, zeta) + [_unsquash(pole, _W_LO, _W_HI)])
        p = _refine(prob, prob.linear_numerator(q, m0), m0)
        cand = (prob.figures(p, m0)[0], p, m0)
        for m in ORDERS[1:]:
            _, p_prev, m_prev = cand
            for wn2, zeta2 in CONTINUATION_PAIRS:
                p = _refine(prob, _add_pair(prob, p_prev, m_prev, wn2, zeta2), m)
                err = prob.figures(p, m)[0]
                if err < cand[0]:
                    cand = (err, p, m)
        if best is None or cand[0] < best[0]:
            best = cand
        if best[0] <= ACCEPT_ERROR:
            break
    err, p, m = best
    _, band, ratio = prob.figures(p, m)
    z, poles, k = _to_zpk(prob, p, m)
    logger.debug("warp correction at Ts = %g s: order %d, max normalised error %.3f (band %.3f, Nyquist ratio %.3f)",
                 ts, m, err, band, ratio)
    return WarpCorrection(zeros=z, poles=poles, gain=k, sample_time=float(ts), order=m, max_error=float(err),
                          band_error=band, nyquist_ratio=ratio)


@functools.lru_cache(maxsize=128)
def _fit_cached(key: bytes, n_z: int, n_p: int, k: float, ts: float) -> WarpCorrection:
    arr = np.frombuffer(key, dtype=complex)
    return _fit((arr[:n_z].copy(), arr[n_z:n_z + n_p].copy(), k), ts)


def fit_warp_correction(zpk: Zpk, sample_time: float) -> WarpCorrection:
    """The unwarping correction ``R_hat`` of a continuous controller at ``sample_time`` (cached).

    Parameters
    ----------
    zpk : (numpy.ndarray, numpy.ndarray, float)
        Zeros, poles, gain of the continuous controller ``C(s)`` (proper, stable).
    sample_time : float
        Ts [s].

    Returns
    -------
    WarpCorrection

    Raises
    ------
    RealisationError
        Improper controller, or a zero/pole of ``C`` on the imaginary axis inside the band.
    """
    z = np.asarray(zpk[0], dtype=complex).ravel()
    p = np.asarray(zpk[1], dtype=complex).ravel()
    key = np.ascontiguousarray(np.r_[z, p]).tobytes()
    return _fit_cached(key, len(z), len(p), float(zpk[2]), float(sample_time))


def corrected_zpk(zpk: Zpk, corr: WarpCorrection) -> Zpk:
    """``G = C R_hat``: the continuous filter fed to the plain bilinear map."""
    z, p, k = zpk
    return (np.r_[np.asarray(z, dtype=complex), corr.zeros], np.r_[np.asarray(p, dtype=complex), corr.poles],
            float(k) * corr.gain)
