"""Discretisation of a continuous controller at the sampling period, as a cascade of low-order sections.

A realisation of ``s^alpha`` has 5 to 13 poles spread over four or five decades (Oustaloup: 0.1 to
3000 rad/s). Discretising it as one polynomial ``num(s)/den(s)`` (``control.sample_system``) loses
the low-frequency poles and zeros in round-off: the discrete FOC deployed with the Oustaloup
realisation had a DC gain of ~0.25 instead of 0, the refined Oustaloup one ~476. Here a controller is
never handled as a high-order polynomial:

* the continuous controller is taken as zeros, poles and gain (`as_zpk`; the outer designs carry
  their factors, `controller.design.outer.OuterDesign.zpk`),
* ``"tustin"`` (optionally pre-warped), ``"tustin-corrected"`` and ``"matched"`` map every zero and
  pole on its own (``z = (2c + s)/(2c - s)`` and ``z = exp(s Ts)``); zeros at ``s = 0`` land exactly
  on ``z = 1``, so the discrete DC gain equals the continuous one (0 for every controller of paper 1
  with ``C'(0) = 0``, offset rejection (39)); the discrete factors are paired into second-order
  sections (`scipy.signal.zpk2sos`) and realised as a cascade of balanced two-state blocks,
* ``"zoh"`` discretises the continuous cascade (balanced, one block per section) exactly with the
  matrix exponential.

``"tustin-corrected"`` (the deployed default, `controller.deployment.realise_outer`)
-------------------------------------------------------------------------------------
Plain Tustin gives ``H(e^{j w Ts}) = C(j nu)``, ``nu = (2/Ts) tan(w Ts / 2)``: for a relative-degree-1
controller (every controller of paper 1) that warping alone costs
``20 log10((w Ts/2) / tan(w Ts/2))`` = -7.8 dB at 0.8 x Nyquist, so plain (or pre-warped) Tustin
cannot meet issue 13's bounds over the whole band. The bilinear map is exact *at the warped
frequency*, so the warping is removed by feeding it ``G(s) = C(s) R_hat(s)`` instead, where ``R_hat``
is a low-order rational fit of the unwarping correction ``R(j nu) = C(j w) / C(j nu)``
(`controller.fractional.warp_correction`: stable by construction, ``R_hat(0) = 1``, deterministic, cached
per controller and Ts). Then ``H(e^{j w Ts}) = G(j nu) ~ C(j w)`` on the whole band. ``G`` is biproper,
so the gain at Nyquist ``H(-1) = G(infinity)`` is finite; the fit also keeps
``|H| / |C| <= NYQUIST_GAIN_LIMIT`` on ``[0.8, 1] x Nyquist``, above the matched band.

Bounds
------
Issue 13: 0.5 dB (`BOUND_DB`) and 3 deg (`BOUND_DEG`) from `W_LOW` = 0.01 rad/s to
`REPORT_NYQUIST_FRACTION` = 0.8 x Nyquist, and equal DC gains. `discretisation_errors` measures the
discrete response against the continuous controller on that band (3000 log-spaced points), both DC
gains, the gain ratio ``|H| / |C|`` above the band up to Nyquist (`NYQUIST_GAIN_LIMIT` = 2) and the
noise gain (H2 norm) of the discrete controller; `check_discretisation` enforces all of them over the
*whole* band and refuses a discretisation that misses one, saying by how much. Measured errors of
the four FOC realisations at Ts = 1 and 2 ms are in docs/campaigns.md, "Discretisation".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import control
import numpy as np
from scipy import linalg, signal

from controller.errors import RealisationError
from controller.fractional.warp_correction import NYQUIST_GAIN_LIMIT as _NYQUIST_GAIN_LIMIT
from controller.fractional.warp_correction import WarpCorrection, corrected_zpk, fit_warp_correction

#: Methods accepted by `discretise`.
METHODS: tuple[str, ...] = ("tustin", "tustin-corrected", "zoh", "matched")
#: Issue 13's acceptance bounds of a discretisation: magnitude [dB] and phase [deg] error.
BOUND_DB: float = 0.5
BOUND_DEG: float = 3.0
#: Lower end of the compared band [rad/s] (issue 13).
W_LOW: float = 0.01
#: Upper end of the compared (and enforced) band, as a fraction of Nyquist ``pi / Ts`` (issue 13).
REPORT_NYQUIST_FRACTION: float = 0.8
#: Largest accepted ``|H(e^{j w Ts})| / |C(j w)|`` from 0.8 x Nyquist to Nyquist (6 dB; defined with the fit in
#: `controller.fractional.warp_correction`).
NYQUIST_GAIN_LIMIT: float = _NYQUIST_GAIN_LIMIT

Zpk = tuple[np.ndarray, np.ndarray, float]


def as_zpk(system: Any) -> Zpk:
    """Zeros, poles and gain of a SISO continuous controller.

    Parameters
    ----------
    system : control.TransferFunction or (zeros, poles, gain)
        A transfer function is factored with `numpy.roots` (fine for the low orders of hand-written
        controllers); designs that know their factors pass them directly.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray, float)
        Complex zeros and poles, real gain ``k`` of ``k prod(s - z) / prod(s - p)``.
    """
    if isinstance(system, tuple) and len(system) == 3:
        z, p, k = system
        return np.asarray(z, dtype=complex).ravel(), np.asarray(p, dtype=complex).ravel(), float(k)
    if hasattr(system, "num") and hasattr(system, "den"):
        num = np.trim_zeros(np.asarray(system.num[0][0], dtype=float), "f")
        den = np.trim_zeros(np.asarray(system.den[0][0], dtype=float), "f")
        if num.size == 0:
            return np.zeros(0, complex), np.roots(den).astype(complex), 0.0
        return np.roots(num).astype(complex), np.roots(den).astype(complex), float(num[0] / den[0])
    raise RealisationError(f"cannot factor {system!r}: give a control.TransferFunction or (zeros, poles, gain)")


def zpk_response(zpk: Zpk, s: np.ndarray) -> np.ndarray:
    """``k prod(s - z) / prod(s - p)`` evaluated factor by factor (no polynomial)."""
    z, p, k = zpk
    s = np.asarray(s, dtype=complex)
    out = np.full(s.shape, complex(k))
    for zi in z:
        out = out * (s - zi)
    for pi in p:
        out = out / (s - pi)
    return out


def zpk_dc_gain(zpk: Zpk) -> float:
    """Gain at ``s = 0`` (``inf`` for a pole at the origin)."""
    z, p, k = zpk
    if np.any(np.abs(z) == 0.0):
        return 0.0
    if np.any(np.abs(p) == 0.0):
        return math.inf
    return float(np.real(k * np.prod(-z) / np.prod(-p)))


@dataclass(frozen=True)
class DiscreteController:
    """A discrete SISO controller as a cascade of sections (what the laws run).

    Attributes
    ----------
    A, B, C, D : numpy.ndarray
        Cascade state space, ``x <- A x + B e``, ``y = C x + D e`` (``B`` (n,), ``C`` (n,), ``D`` ()).
    dt : float
        Sampling period [s].
    sos : numpy.ndarray or None
        Second-order sections ``[b0 b1 b2 1 a1 a2]`` (``tustin``/``matched``), gain included.
    zpk : tuple or None
        Discrete zeros, poles, gain (``tustin``/``matched``).
    method : str
    prewarp : float or None
    correction : WarpCorrection or None
        The unwarping correction ``R_hat`` of ``"tustin-corrected"`` (the law runs ``C R_hat`` mapped by
        plain Tustin).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    sos: np.ndarray | None
    zpk: Zpk | None
    method: str
    prewarp: float | None
    correction: WarpCorrection | None = None

    @property
    def order(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    def __call__(self, z: Any) -> Any:
        """Response at complex ``z`` (scalar or array)."""
        z = np.asarray(z, dtype=complex)
        if self.sos is not None:
            out = np.ones(z.shape, dtype=complex)
            for b0, b1, b2, _, a1, a2 in self.sos:
                out = out * (b0 * z * z + b1 * z + b2) / (z * z + a1 * z + a2)
            return out if out.shape else complex(out)
        flat = z.ravel()
        n = self.order
        res = np.empty(flat.shape, dtype=complex)
        for i, zi in enumerate(flat):
            res[i] = self.C @ np.linalg.solve(zi * np.eye(n) - self.A, self.B) + self.D if n else self.D
        return res.reshape(z.shape) if z.shape else complex(res[0])

    def frequency_response(self, w: np.ndarray) -> np.ndarray:
        """``C(e^{j w Ts})`` at frequencies ``w`` [rad/s]."""
        return np.asarray(self(np.exp(1j * np.asarray(w, dtype=float) * self.dt)))

    @property
    def dc_gain(self) -> float:
        """Gain at ``z = 1`` (exactly 0 when a zero sits on ``z = 1``)."""
        if self.zpk is not None:
            z, p, k = self.zpk
            if np.any(z == 1.0):
                return 0.0
            if np.any(p == 1.0):
                return math.inf
            return float(np.real(k * np.prod(1.0 - z) / np.prod(1.0 - p)))
        n = self.order
        try:
            return float(np.real(self.C @ np.linalg.solve(np.eye(n) - self.A, self.B) + self.D)) if n else float(self.D)
        except np.linalg.LinAlgError:
            return math.inf

    @property
    def h2_norm(self) -> float:
        """Noise gain ``sqrt(sum_k h_k^2)``: output RMS per unit white input sampled at Ts."""
        n = self.order
        d = float(self.D)
        if n == 0:
            return abs(d)
        P = linalg.solve_discrete_lyapunov(self.A, np.outer(self.B, self.B))
        return math.sqrt(max(d * d + float(self.C @ P @ self.C), 0.0))

    def to_tf(self) -> control.TransferFunction:
        """The cascade as one discrete transfer function (for display only: high orders lose digits)."""
        if self.sos is not None:
            num, den = signal.sos2tf(self.sos)
            return control.tf(num, den, self.dt)
        return control.ss2tf(control.ss(self.A, self.B[:, None], self.C[None, :], self.D, self.dt))


def _check_args(sample_time: float, method: str, prewarp: float | None) -> None:
    if not (sample_time > 0 and math.isfinite(sample_time)):
        raise RealisationError(f"discretise: sample_time = {sample_time!r} must be positive")
    if method not in METHODS:
        raise RealisationError(f"discretise: unknown method {method!r}: choose one of {', '.join(METHODS)}")
    if prewarp is not None:
        if method != "tustin":  # the corrected map is plain Tustin: the correction replaces pre-warping
            raise RealisationError("discretise: prewarp applies to the 'tustin' method only")
        if not 0.0 < prewarp < math.pi / sample_time:
            raise RealisationError(f"discretise: prewarp = {prewarp} rad/s must be in (0, pi/Ts = "
                                   f"{math.pi / sample_time:.1f})")


def _is_zero(x: complex, scale: float) -> bool:
    return abs(x) <= 1e-12 * max(1.0, scale)


def discretise(system: Any, sample_time: float, method: str = "tustin",
               prewarp: float | None = None) -> DiscreteController:
    """Discrete cascade realisation of a proper continuous controller.

    Parameters
    ----------
    system : control.TransferFunction or (zeros, poles, gain)
        Continuous and proper (improper controllers such as ``K s`` must be made proper first).
    sample_time : float
        Ts [s].
    method : str, optional
        ``"tustin"`` (bilinear, optionally pre-warped), ``"tustin-corrected"`` (plain bilinear map of
        ``C R_hat``, `controller.fractional.warp_correction`), ``"zoh"`` or ``"matched"``.
    prewarp : float, optional
        Pre-warping frequency [rad/s] for Tustin (e.g. the crossover ``w_c``); below ``pi / Ts``.

    Returns
    -------
    DiscreteController

    Raises
    ------
    RealisationError
        Improper, already discrete, bad method or pre-warp frequency.
    """
    _check_args(sample_time, method, prewarp)
    if hasattr(system, "dt") and not control.isctime(system, strict=True):
        raise RealisationError("discretise: the transfer function is already discrete")
    z, p, k = as_zpk(system)
    if len(z) > len(p):
        raise RealisationError("discretise: improper transfer function (e.g. an ideal derivative K s); make it "
                               "proper first, e.g. OuterDesign.realisable(tau)")
    if np.any(p.real > 0):
        raise RealisationError(f"discretise: unstable poles {p[p.real > 0]}: not a controller this package deploys")
    if method == "zoh":
        return _zoh(z, p, k, sample_time)
    correction = None
    if method == "tustin-corrected":
        correction = fit_warp_correction((z, p, k), sample_time)
        z, p, k = corrected_zpk((z, p, k), correction)
    scale = 1.0 / sample_time      # zeros this close to s = 0 (relative to 1/Ts) map to z = 1 exactly
    if method in ("tustin", "tustin-corrected"):
        c = 1.0 / sample_time if prewarp is None else prewarp / (2.0 * math.tan(prewarp * sample_time / 2.0))
        two_c = 2.0 * c
        zd = np.array([1.0 + 0j if _is_zero(zi, scale) else (two_c + zi) / (two_c - zi) for zi in z])
        pd = (two_c + p) / (two_c - p)
        # k prod(s - z)/prod(s - p) with s = 2c (z-1)/(z+1): each factor (s - a) becomes
        # (2c - a) (z - z_a) / (z + 1), a zero at the origin 2c (z - 1)/(z + 1)
        kd = k * np.prod([two_c if _is_zero(zi, scale) else two_c - zi for zi in z]) / np.prod(two_c - p)
        zd = np.concatenate([zd, -np.ones(len(p) - len(z))])
    else:  # matched
        zd = np.array([1.0 + 0j if _is_zero(zi, scale) else np.exp(zi * sample_time) for zi in z])
        pd = np.exp(p * sample_time)
        zd = np.concatenate([zd, -np.ones(len(p) - len(z))])
        # gain: the continuous response at a reference frequency (DC if finite and nonzero, else w_ref)
        w_ref = _reference_frequency(z, p, sample_time)
        hc = zpk_response((z, p, k), np.array([1j * w_ref]))[0]
        e = np.exp(1j * w_ref * sample_time)
        hd = np.prod(e - zd) / np.prod(e - pd)
        kd = abs(hc) / abs(hd) * np.sign(np.real(hc / hd)) if hd != 0 else 0.0
    kd = float(np.real(kd))
    zd, pd = _conjugate_clean(zd), _conjugate_clean(pd)
    # 'minimal': no extra pole/zero at the origin for an odd order (the state count is the order)
    sos = _standard_sections(signal.zpk2sos(zd, pd, kd, pairing="minimal"))
    A, B, C, D = _cascade(sos)
    return DiscreteController(A=A, B=B, C=C, D=D, dt=float(sample_time), sos=sos, zpk=(zd, pd, kd), method=method,
                              prewarp=prewarp, correction=correction)


def _reference_frequency(z: np.ndarray, p: np.ndarray, ts: float) -> float:
    mags = np.abs(np.concatenate([z, p]))
    mags = mags[mags > 0]
    w = float(np.exp(np.mean(np.log(mags)))) if mags.size else 1.0
    return min(w, 0.1 * math.pi / ts)


def _conjugate_clean(r: np.ndarray) -> np.ndarray:
    """Make near-real roots exactly real and complex ones exact conjugate pairs (for zpk2sos)."""
    r = np.asarray(r, dtype=complex)
    out = []
    used = np.zeros(len(r), dtype=bool)
    for i, ri in enumerate(r):
        if used[i]:
            continue
        used[i] = True
        if abs(ri.imag) <= 1e-10 * max(1.0, abs(ri)):
            out.append(complex(ri.real, 0.0))
            continue
        j = min((j for j in range(len(r)) if not used[j]), key=lambda j: abs(r[j] - ri.conjugate()), default=None)
        if j is None:
            raise RealisationError(f"complex root {ri} has no conjugate: the controller is not real")
        used[j] = True
        m = 0.5 * (ri + r[j].conjugate())
        out += [m, m.conjugate()]
    return np.array(out)


def _standard_sections(sos: np.ndarray) -> np.ndarray:
    """First-order sections of ``pairing='minimal'`` (``[0, b0, b1, 0, 1, a1]``) as ``[b0, b1, 0, 1, a1, 0]``."""
    sos = np.asarray(sos, dtype=float).copy()
    for row in sos:
        if row[3] == 0.0:
            row[:] = np.array([row[1], row[2], 0.0, row[4], row[5], 0.0]) / row[4]
    return sos


def _section_ss(b: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, ...]:
    """Balanced state space of one discrete section ``(b0 + b1 q^-1 + b2 q^-2)/(1 + a1 q^-1 + a2 q^-2)``."""
    b0, b1, b2 = (float(x) for x in b)
    a1, a2 = float(a[1]), float(a[2])
    if a2 == 0.0 and b2 == 0.0:      # first-order section
        if a1 == 0.0 and b1 == 0.0:
            return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[b0]])
        A = np.array([[-a1]])
        B = np.array([[1.0]])
        C = np.array([[b1 - b0 * a1]])
    else:                            # controllable canonical form, then balanced
        A = np.array([[-a1, -a2], [1.0, 0.0]])
        B = np.array([[1.0], [0.0]])
        C = np.array([[b1 - b0 * a1, b2 - b0 * a2]])
    D = np.array([[b0]])
    A, (sc, _) = linalg.matrix_balance(A, permute=False, separate=True)
    B = B / sc[:, None]
    C = C * sc[None, :]
    # equalise the input and output coupling of the block (similarity by a scalar)
    nb, nc = float(np.linalg.norm(B)), float(np.linalg.norm(C))
    if nb > 0 and nc > 0:
        t = math.sqrt(nc / nb)
        B, C = B * t, C / t
    return A, B, C, D


def _series(s1: tuple[np.ndarray, ...], s2: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """``s2`` after ``s1``."""
    A1, B1, C1, D1 = s1
    A2, B2, C2, D2 = s2
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.zeros((n1 + n2, n1 + n2))
    A[:n1, :n1] = A1
    A[n1:, n1:] = A2
    A[n1:, :n1] = B2 @ C1
    B = np.vstack([B1, B2 @ D1])
    C = np.hstack([D2 @ C1, C2])
    D = D2 @ D1
    return A, B, C, D


def _cascade(sos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cascade of balanced sections; the overall gain is spread evenly (in log) over the sections."""
    sos = np.asarray(sos, dtype=float).copy()
    gains = []
    for row in sos:
        g = float(np.max(np.abs(row[:3])))
        gains.append(g if g > 0 else 1.0)
        row[:3] /= gains[-1]
    total = float(np.prod(gains))
    per = abs(total) ** (1.0 / len(sos)) if total != 0 else 0.0
    acc: tuple[np.ndarray, ...] = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[1.0]]))
    for i, row in enumerate(sos):
        g = per * (math.copysign(1.0, total) if i == 0 else 1.0)
        acc = _series(acc, _section_ss(row[:3] * g, row[3:]))
    A, B, C, D = acc
    return (np.ascontiguousarray(A), np.ascontiguousarray(B[:, 0]), np.ascontiguousarray(C[0, :]),
            np.asarray(D[0, 0]))


def _continuous_cascade(z: np.ndarray, p: np.ndarray, k: float) -> tuple[np.ndarray, ...]:
    """Balanced continuous cascade (sections paired like `zpk2sos`, but in s)."""
    sos = signal.zpk2sos(_conjugate_clean(z), _conjugate_clean(p), k, analog=True)
    acc: tuple[np.ndarray, ...] = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[1.0]]))
    for row in sos:
        b, a = row[:3], row[3:]
        if a[0] == 0.0:                                    # first order: (b1 s + b2)/(s + a2)
            b, a = np.array([b[1], b[2], 0.0]), np.array([a[1], a[2], 0.0])
            if a[0] == 0.0:
                acc = _series(acc, (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[b[1] / a[1]]])))
                continue
            A = np.array([[-a[1] / a[0]]])
            B = np.array([[1.0]])
            C = np.array([[b[1] / a[0] - b[0] / a[0] * a[1] / a[0]]])
            D = np.array([[b[0] / a[0]]])
        else:
            b, a = b / a[0], a / a[0]
            A = np.array([[-a[1], -a[2]], [1.0, 0.0]])
            B = np.array([[1.0], [0.0]])
            C = np.array([[b[1] - b[0] * a[1], b[2] - b[0] * a[2]]])
            D = np.array([[b[0]]])
        A, (sc, _) = linalg.matrix_balance(A, permute=False, separate=True)
        acc = _series(acc, (A, B / sc[:, None], C * sc[None, :], D))
    return acc


def _zoh(z: np.ndarray, p: np.ndarray, k: float, ts: float) -> DiscreteController:
    A, B, C, D = _continuous_cascade(z, p, k)
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A * ts
    M[:n, n:] = B * ts
    E = linalg.expm(M)
    Ad, Bd = E[:n, :n], E[:n, n:]
    return DiscreteController(A=np.ascontiguousarray(Ad), B=np.ascontiguousarray(Bd[:, 0]),
                              C=np.ascontiguousarray(C[0, :]), D=np.asarray(D[0, 0]), dt=float(ts), sos=None,
                              zpk=None, method="zoh", prewarp=None)


def state_space_realisation(disc: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C, D)`` of a discrete controller, as the law runs it.

    For a discrete ``disc`` the per-sample update is ``x <- A x + B e``, ``y = C x + D e`` (compute
    ``y`` before updating ``x``).

    Parameters
    ----------
    disc : DiscreteController or control.TransferFunction
        A `DiscreteController`, or a discrete transfer function (factored into sections first).

    Returns
    -------
    tuple of numpy.ndarray
        ``A`` (n, n), ``B`` (n,), ``C`` (n,), ``D`` scalar array of shape () -- float64, C-contiguous.
    """
    if isinstance(disc, DiscreteController):
        return disc.A.copy(), disc.B.copy(), disc.C.copy(), disc.D.copy()
    z, p, k = as_zpk(disc)
    if len(z) > len(p):
        raise RealisationError("state_space_realisation: improper transfer function")
    return _cascade(_standard_sections(signal.zpk2sos(_conjugate_clean(z), _conjugate_clean(p), k, pairing="minimal")))


@dataclass(frozen=True)
class DiscretisationErrors:
    """A discrete controller against its continuous original.

    Attributes
    ----------
    band : tuple of float
        Compared and enforced band ``[0.01 rad/s, 0.8 pi/Ts]``.
    max_magnitude_error_db, max_phase_error_deg : float
        Largest errors on ``band``.
    checked_band, checked_magnitude_error_db, checked_phase_error_deg
        The enforced band and its errors: the same as ``band`` and the ``max_*`` errors (the bounds are
        enforced over the whole band; kept under these names for the readers of the report).
    dc_gain_continuous, dc_gain_discrete : float
        Gains at ``s = 0`` and ``z = 1``.
    warping_residual_db : float
        Largest difference over ``band`` between the discrete response and the continuous filter fed to
        the bilinear map (``C``, or ``C R_hat`` for ``tustin-corrected``) at the warped frequency (0 up
        to round-off for an exact bilinear map; NaN for the other methods).
    nyquist_gain_continuous, nyquist_gain_discrete : float
        ``|C(j pi/Ts)|`` and ``|H(-1)|``.
    nyquist_gain_ratio : float
        Largest ``|H(e^{j w Ts})| / |C(j w)|`` on ``[0.8, 1] x Nyquist`` (above ``band``).
    h2_norm_discrete : float
        Noise gain of the discrete controller (`DiscreteController.h2_norm`).
    method : str
    prewarp : float or None
    correction_order : int
        Order of ``R_hat`` (0 without correction).
    """

    band: tuple[float, float]
    max_magnitude_error_db: float
    max_phase_error_deg: float
    checked_band: tuple[float, float]
    checked_magnitude_error_db: float
    checked_phase_error_deg: float
    dc_gain_continuous: float
    dc_gain_discrete: float
    warping_residual_db: float
    nyquist_gain_continuous: float = math.nan
    nyquist_gain_discrete: float = math.nan
    nyquist_gain_ratio: float = math.nan
    h2_norm_discrete: float = math.nan
    method: str = ""
    prewarp: float | None = None
    correction_order: int = 0

    def as_dict(self) -> dict[str, Any]:
        """Plain-data form."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def _errors(hc: np.ndarray, hd: np.ndarray) -> tuple[float, float]:
    ratio = hd / hc
    return (float(np.max(np.abs(20.0 * np.log10(np.abs(ratio))))),
            float(np.max(np.abs(np.degrees(np.angle(ratio))))))


def _above_band_frequencies(ts: float, n: int = 400) -> np.ndarray:
    """``[0.8, 1] x Nyquist``: linear in ``w`` and log-spaced in the warped frequency (dense near Nyquist)."""
    nyq = math.pi / ts
    lo = REPORT_NYQUIST_FRACTION * nyq
    nu_lo = 2.0 / ts * math.tan(lo * ts / 2.0)
    w_nu = 2.0 / ts * np.arctan(nu_lo * np.logspace(0.0, 5.0, n) * ts / 2.0)
    return np.unique(np.r_[np.linspace(lo, nyq, n), w_nu, nyq])


def discretisation_errors(continuous: Any, disc: DiscreteController, n: int = 3000) -> DiscretisationErrors:
    """Frequency-response, DC, above-band and noise figures of ``disc`` against ``continuous`` (tf or zpk)."""
    zpk = as_zpk(continuous)
    ts = disc.dt
    nyq = math.pi / ts
    hi = REPORT_NYQUIST_FRACTION * nyq
    w = np.logspace(math.log10(W_LOW), math.log10(hi), n)
    hc = zpk_response(zpk, 1j * w)
    hd = disc.frequency_response(w)
    e_db, e_deg = _errors(hc, hd)
    resid = math.nan
    if disc.method in ("tustin", "tustin-corrected"):
        c = 1.0 / ts if disc.prewarp is None else disc.prewarp / (2.0 * math.tan(disc.prewarp * ts / 2.0))
        wa = 2.0 * c * np.tan(w * ts / 2.0)
        fed = corrected_zpk(zpk, disc.correction) if disc.correction is not None else zpk
        resid = _errors(zpk_response(fed, 1j * wa), hd)[0]
    wn = _above_band_frequencies(ts)
    ratio = float(np.max(np.abs(disc.frequency_response(wn)) / np.abs(zpk_response(zpk, 1j * wn))))
    return DiscretisationErrors(band=(W_LOW, hi), max_magnitude_error_db=e_db, max_phase_error_deg=e_deg,
                                checked_band=(W_LOW, hi), checked_magnitude_error_db=e_db,
                                checked_phase_error_deg=e_deg, dc_gain_continuous=zpk_dc_gain(zpk),
                                dc_gain_discrete=disc.dc_gain, warping_residual_db=resid,
                                nyquist_gain_continuous=float(abs(zpk_response(zpk, np.array([1j * nyq]))[0])),
                                nyquist_gain_discrete=float(abs(complex(disc(-1.0)))),
                                nyquist_gain_ratio=ratio, h2_norm_discrete=disc.h2_norm, method=disc.method,
                                prewarp=disc.prewarp,
                                correction_order=disc.correction.order if disc.correction is not None else 0)


def dc_gains_match(err: DiscretisationErrors, scale: float) -> bool:
    """Whether the discrete DC gain equals the continuous one (to ``1e-9 scale``; both infinite counts)."""
    a, b = err.dc_gain_continuous, err.dc_gain_discrete
    if math.isinf(a) or math.isinf(b):
        return math.isinf(a) and math.isinf(b)
    return abs(a - b) <= 1e-9 * max(abs(scale), abs(a), 1e-300)


def check_discretisation(err: DiscretisationErrors, scale: float, what: str = "controller") -> None:
    """Raise `RealisationError` when ``err`` misses a bound, saying by how much.

    Enforced: `BOUND_DB` and `BOUND_DEG` over the whole band ``[0.01 rad/s, 0.8 pi/Ts]``, equal DC
    gains, and ``|H| / |C| <= NYQUIST_GAIN_LIMIT`` from 0.8 x Nyquist to Nyquist (when measured).

    Parameters
    ----------
    err : DiscretisationErrors
    scale : float
        A typical magnitude of the controller (e.g. ``|C'(j w_c)|``) for the DC comparison.
    what : str
        Name used in the message.
    """
    problems = []
    if not err.max_magnitude_error_db <= BOUND_DB:
        problems.append(f"magnitude error {err.max_magnitude_error_db:.3g} dB > {BOUND_DB} dB "
                        f"(by {err.max_magnitude_error_db - BOUND_DB:.3g} dB)")
    if not err.max_phase_error_deg <= BOUND_DEG:
        problems.append(f"phase error {err.max_phase_error_deg:.3g} deg > {BOUND_DEG} deg "
                        f"(by {err.max_phase_error_deg - BOUND_DEG:.3g} deg)")
    if not dc_gains_match(err, scale):
        problems.append(f"DC gain {err.dc_gain_discrete:.6g} instead of {err.dc_gain_continuous:.6g} "
                        f"(off by {abs(err.dc_gain_discrete - err.dc_gain_continuous):.3g})")
    if not (math.isnan(err.nyquist_gain_ratio) or err.nyquist_gain_ratio <= NYQUIST_GAIN_LIMIT):
        problems.append(f"gain above the band up to Nyquist {err.nyquist_gain_ratio:.3g} x the continuous one > "
                        f"{NYQUIST_GAIN_LIMIT:g} x (by {err.nyquist_gain_ratio / NYQUIST_GAIN_LIMIT:.3g} x)")
    if problems:
        lo, hi = err.band
        raise RealisationError(f"{what}: the discrete response misses the bounds on [{lo:g}, {hi:.4g}] rad/s: "
                               + "; ".join(problems))
