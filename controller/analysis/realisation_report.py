"""Error reports of integer-order realisations and discretisations (paper 1 Sec. VI-H).

For a realisation ``C'_r`` of an ideal ``C'``, Sec. VI-H checks (1) the Xi condition (24), (2) eps*,
(3) the errors in phase margin and gain crossover (0.2 deg and -0.1 rad/s for (67)) and (4) the
maximum error of the sensitivity functions (60)-(62) over ``(pi/(10000 Ts), pi/Ts)`` (2 dB for (67)).
`realisation_report` computes (1), (3), (4) and the linear eps bound; `discretisation_report` compares
a discrete controller with its continuous design up to a fraction of the Nyquist frequency.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import control
import numpy as np

from controller.analysis.frequency import loop_margins, response_of, slow_loop
from controller.analysis.sensitivity import paper_band, sensitivities
from controller.analysis.stability import linear_eps_bound, xi_eigenvalues


@dataclass(frozen=True)
class RealisationReport:
    """Errors of a realisation against the ideal design (all "realised minus ideal").

    Attributes
    ----------
    phase_margin_error_deg, crossover_error : float
        With the fast dynamics (52) [deg], [rad/s].
    phase_margin_error_slow_deg, crossover_error_slow : float
        Without them (50).
    max_s_phi_error_db, max_s_u_error_db : float
        Max ``| |S_r| - |S| |`` in dB over the band, for (60) and (61) ((62) is proportional to (61)).
    band : tuple of float
        The band [rad/s].
    xi_max_real_part : float
        Max real part of the eigenvalues of Xi (24) with the realisation.
    eps_bound : float
        `controller.analysis.stability.linear_eps_bound` of the realisation.
    order : int
        Order of the realisation.
    """

    phase_margin_error_deg: float
    crossover_error: float
    phase_margin_error_slow_deg: float
    crossover_error_slow: float
    max_s_phi_error_db: float
    max_s_u_error_db: float
    band: tuple[float, float]
    xi_max_real_part: float
    eps_bound: float
    order: int

    def as_dict(self) -> dict[str, Any]:
        """Plain-data form."""
        return asdict(self)


def realisation_report(c_ideal: Any, c_real: control.TransferFunction, w2: float, eps: float, *,
                       sample_time: float = 2e-3, n: int = 4000) -> RealisationReport:
    """Compare a realisation with the ideal controller as paper 1 Sec. VI-H does.

    Parameters
    ----------
    c_ideal : callable
        ``s -> C'(s)`` of the ideal controller.
    c_real : control.TransferFunction
        Its integer-order realisation.
    w2 : float
        ``omega^2``.
    eps : float
        Inner-loop time constant [s].
    sample_time : float, optional
        Ts for the band ``(pi/(10000 Ts), pi/Ts)``.
    n : int, optional
        Frequency points on the band.
    """
    w_res = math.sqrt(w2)
    mi = loop_margins(slow_loop(c_ideal, w2, eps), w_min=w_res)
    mr = loop_margins(slow_loop(c_real, w2, eps), w_min=w_res)
    mi0 = loop_margins(slow_loop(c_ideal, w2, 0.0), w_min=w_res)
    mr0 = loop_margins(slow_loop(c_real, w2, 0.0), w_min=w_res)
    band = paper_band(sample_time)
    w = np.logspace(math.log10(band[0]), math.log10(band[1]), n)
    si = sensitivities(c_ideal, w2, w)
    sr = sensitivities(response_of(c_real), w2, w)
    e_phi = float(np.max(np.abs(sr.magnitude_db("s_phi") - si.magnitude_db("s_phi"))))
    e_u = float(np.max(np.abs(sr.magnitude_db("s_u1") - si.magnitude_db("s_u1"))))
    xi = xi_eigenvalues(c_real, w2)
    return RealisationReport(
        phase_margin_error_deg=mr.phi_m_deg - mi.phi_m_deg, crossover_error=mr.w_c - mi.w_c,
        phase_margin_error_slow_deg=mr0.phi_m_deg - mi0.phi_m_deg, crossover_error_slow=mr0.w_c - mi0.w_c,
        max_s_phi_error_db=e_phi, max_s_u_error_db=e_u, band=band, xi_max_real_part=xi.max_real_part,
        eps_bound=linear_eps_bound(c_real, w2), order=len(np.trim_zeros(np.asarray(c_real.den[0][0]), "f")) - 1)


@dataclass(frozen=True)
class DiscretisationReport:
    """Discrete vs continuous frequency response up to ``w_max``.

    Attributes
    ----------
    w_max : float
        Upper frequency of the comparison [rad/s] (a fraction of ``pi / Ts``).
    max_magnitude_error_db, max_phase_error_deg : float
        Largest errors on ``[w_max / 1000, w_max]``.
    """

    w_max: float
    max_magnitude_error_db: float
    max_phase_error_deg: float

    def as_dict(self) -> dict[str, Any]:
        """Plain-data form."""
        return asdict(self)


def discretisation_report(c_cont: Any, c_disc: Any, nyquist_fraction: float = 1.0 / 3.0,
                          n: int = 2000) -> DiscretisationReport:
    """Frequency-response error of a discretisation up to ``nyquist_fraction * pi / Ts``.

    ``c_cont``: a continuous transfer function or ``(zeros, poles, gain)``; ``c_disc``: a
    `controller.fractional.discretisation.DiscreteController` (or a discrete transfer function of low
    order). The full report of a deployed controller is
    `controller.fractional.discretisation.discretisation_errors`.
    """
    from controller.fractional.discretisation import as_zpk, zpk_response

    ts = float(c_disc.dt)
    w_max = nyquist_fraction * math.pi / ts
    w = np.logspace(math.log10(w_max) - 3.0, math.log10(w_max), n)
    hc = zpk_response(as_zpk(c_cont), 1j * w)
    z = np.exp(1j * w * ts)
    hd = np.asarray(c_disc(z), dtype=complex)
    ratio = hd / hc
    return DiscretisationReport(w_max=w_max, max_magnitude_error_db=float(np.max(np.abs(20 * np.log10(np.abs(ratio))))),
                                max_phase_error_deg=float(np.max(np.abs(np.degrees(np.angle(ratio))))))


@dataclass(frozen=True)
class GrunwaldReport:
    """Grunwald-Letnikov realisation of ``s^alpha`` (paper 2 (72)) against the ideal operator.

    Attributes
    ----------
    dc_gain : float
        DC gain of the truncated kernel (ideal: 0).
    max_magnitude_error_db, max_phase_error_deg : float
        Over ``[w_lo, pi / (3 Ts)]``.
        The phase error at the top of the band is the backward-difference lag ``alpha w Ts / 2``
        (48 deg for alpha = 1.6 at pi/(3 Ts), Ts = 1 ms); the magnitude error at the bottom is the
        truncation (short memory).
    band : tuple of float
        That band [rad/s].
    crossover_magnitude_error_db, crossover_phase_error_deg : float
        Over ``[w_c0 / 3, 3 w_c0]``.
    phase_margin_error_deg, crossover_error : float
        Free-motion loop of paper 2 with the GL operator vs the ideal D^alpha controller.
    """

    dc_gain: float
    max_magnitude_error_db: float
    max_phase_error_deg: float
    band: tuple[float, float]
    crossover_magnitude_error_db: float
    crossover_phase_error_deg: float
    phase_margin_error_deg: float
    crossover_error: float

    def as_dict(self) -> dict[str, Any]:
        """Plain-data form."""
        return asdict(self)


def grunwald_report(design: Any, sample_time: float = 1e-3, memory: int = 500, w_lo: float = 1.0,
                    remove_dc: bool = False) -> GrunwaldReport:
    """Error report of the GL implementation of a `controller.design.force.DalphaDesign` (Sec. 4.6)."""
    from controller.fractional.grunwald import GrunwaldLetnikovFilter

    gl = GrunwaldLetnikovFilter(design.alpha, sample_time, memory, remove_dc=remove_dc)
    hi = math.pi / (3.0 * sample_time)
    w = np.logspace(math.log10(w_lo), math.log10(hi), 600)
    ratio = gl.frequency_response(w) / (1j * w) ** design.alpha
    wx = np.linspace(design.w_c0 / 3.0, 3.0 * design.w_c0, 200)
    ratio_x = gl.frequency_response(wx) / (1j * wx) ** design.alpha
    robot, eps, mu, kf = design.robot, design.eps, design.mu, design.k_f
    plant = robot.plant()

    def loop_ideal(s: Any) -> Any:
        s = np.asarray(s, dtype=complex)
        return design.c_prime_ideal(s) / (1.0 + eps * s) ** 2 * plant(s)

    def loop_gl(s: Any) -> Any:
        s = np.asarray(s, dtype=complex)
        d = gl.frequency_response(np.atleast_1d(s.imag)).reshape(s.shape)
        return kf * d / (1.0 + mu * s) ** 2 / (1.0 + eps * s) ** 2 * plant(s)

    band = (max(robot.w0 * 1.01, 1.0), hi)
    mi = loop_margins(loop_ideal, w_min=robot.w0, band=band, n=4000)
    mg = loop_margins(loop_gl, w_min=robot.w0, band=band, n=4000)
    return GrunwaldReport(dc_gain=gl.dc_gain,
                          max_magnitude_error_db=float(np.max(np.abs(20 * np.log10(np.abs(ratio))))),
                          max_phase_error_deg=float(np.max(np.abs(np.degrees(np.angle(ratio))))),
                          band=(w_lo, hi),
                          crossover_magnitude_error_db=float(np.max(np.abs(20 * np.log10(np.abs(ratio_x))))),
                          crossover_phase_error_deg=float(np.max(np.abs(np.degrees(np.angle(ratio_x))))),
                          phase_margin_error_deg=mg.phi_m_deg - mi.phi_m_deg,
                          crossover_error=mg.w_c - mi.w_c)
