"""What `controller.registry` deploys beside the design: the checked discrete outer controller and the
friction remedy of the inner loops.

* `realise_outer`: ``C'(s)`` of an `controller.design.outer.OuterDesign` (its factors, never a
  polynomial) discretised as a cascade (`controller.fractional.discretise`; by default the
  warping-corrected Tustin map, `controller.fractional.warp_correction`), compared with the continuous
  controller from 0.01 rad/s to 0.8 x Nyquist and refused when it misses the bounds
  (`check_discretisation`: 0.5 dB, 3 deg, the DC gain, the gain up to Nyquist), with a message that
  says by how much.
* `noise_gains`: how the strain-gauge noise reaches the inner-loop error ``E = u_hat - theta`` through the
  outer law (standard deviation per unit gauge noise, white at Ts) and the slow-loop gain ``g`` from the
  motor angle to ``E`` that `controller.design.friction_cycle` needs.
* `remedy_designs`: the dead zone and gain scale of both motors (`design_dead_zone`) for a law.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import linalg

from controller.design.friction_cycle import DeadZoneDesign, MotorFriction, design_dead_zone
from controller.design.inner_loop import InnerLoopDesign
from controller.design.outer import OuterDesign
from controller.errors import ControllerError
from controller.fractional.discretisation import (DiscreteController, DiscretisationErrors, check_discretisation,
                                                  discretisation_errors, discretise, zpk_response)
from controller.laws.robots import Robot2Dof

logger = logging.getLogger(__name__)

__all__ = ["RealisedOuter", "noise_gains", "realise_outer", "remedy_designs"]


@dataclass(frozen=True)
class RealisedOuter:
    """A deployed outer controller: the discrete cascade and its errors against the continuous one."""

    discrete: DiscreteController
    errors: DiscretisationErrors
    zpk: tuple


def realise_outer(design: OuterDesign, sample_time: float, *, method: str = "tustin", prewarp: bool = True,
                  tau_d: float | None = None, check: bool = True, warp_correction: bool = True) -> RealisedOuter:
    """Discretise ``design.c_prime`` (made proper with ``tau_d``, default Ts, for ``ioc57``) and check it.

    Parameters
    ----------
    design : OuterDesign
    sample_time : float
        Ts [s].
    method : str, optional
        ``"tustin"`` (default), ``"tustin-corrected"``, ``"zoh"`` or ``"matched"``
        (`controller.fractional.discretisation.discretise`).
    prewarp : bool, optional
        Pre-warp Tustin at ``w_c``: used only without the warp correction (the corrected map is plain
        Tustin; the correction matches the response at every frequency of the band, ``w_c`` included).
    tau_d : float, optional
        Dirty-derivative time constant of an improper ``C'`` (default Ts).
    check : bool, optional
        Refuse a discretisation that misses the bounds.
    warp_correction : bool, optional
        With ``method="tustin"``: discretise ``C' R_hat`` by plain Tustin (``"tustin-corrected"``, the
        default deployment); False gives the uncorrected (pre-warped) Tustin map, which misses the
        bounds near 0.8 x Nyquist.

    Raises
    ------
    RealisationError
        The discrete response misses the bounds (`controller.fractional.discretisation`).
    """
    tau = sample_time if tau_d is None else float(tau_d)
    zpk = design.realisable_zpk(tau)
    if method == "tustin" and warp_correction:
        method = "tustin-corrected"
    w_pre = float(design.w_c) if (prewarp and method == "tustin") else None
    disc = discretise(zpk, sample_time, method=method, prewarp=w_pre)
    err = discretisation_errors(zpk, disc)
    logger.debug("%s at Ts = %g s by %s: %.3f dB, %.2f deg, Nyquist gain ratio %.3g, H2 %.4g", design.name,
                 sample_time, method, err.max_magnitude_error_db, err.max_phase_error_deg, err.nyquist_gain_ratio,
                 err.h2_norm_discrete)
    if check:
        scale = abs(complex(zpk_response(zpk, np.array([1j * design.w_c]))[0]))
        what = (f"{design.name} ({design.realisation}, band {list(design.realisation_band)}, order "
                f"{design.realisation_order}) at Ts = {sample_time:g} s by {method}" if design.name == "foc"
                else f"{design.name} at Ts = {sample_time:g} s by {method}")
        check_discretisation(err, scale, what)
    return RealisedOuter(discrete=disc, errors=err, zpk=zpk)


def _h2_squared(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: float) -> float:
    """``sum_k h_k^2`` of a stable discrete SISO system (unit white noise in, output variance)."""
    n = A.shape[0]
    if n == 0:
        return float(D * D)
    P = linalg.solve_discrete_lyapunov(A, np.outer(B, B))
    return float(D * D + C @ P @ C)


def _series(s1: tuple, s2: tuple) -> tuple:
    A1, B1, C1, D1 = s1
    A2, B2, C2, D2 = s2
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.zeros((n1 + n2, n1 + n2))
    A[:n1, :n1] = A1
    A[n1:, n1:] = A2
    A[n1:, :n1] = np.outer(B2, C1)
    return A, np.concatenate([B1, B2 * D1]), np.concatenate([D2 * C1, C2]), D2 * D1


def _command_noise_system(inner: InnerLoopDesign, sample_time: float) -> tuple:
    """The PID's proportional and lag parts on the error, as the law discretises them (gain scale 1)."""
    h = inner.h
    half = 0.5 * sample_time
    alpha = (1.0 - h * half) / (1.0 + h * half)
    beta = half / (1.0 + h * half)
    l1 = inner.a1 - inner.a2 * h - inner.a0 / h
    # y = a2 e + lag, lag = beta l1 (z + 1)/(z - alpha) e
    return np.array([[alpha]]), np.array([1.0]), np.array([beta * (1.0 + alpha) * l1]), inner.a2 + beta * l1


def noise_gains(name: str, robot: Robot2Dof, outer: RealisedOuter | None, w2: float,
                static_gains: tuple[float, float] | None, velocity_tau: float,
                sample_time: float) -> tuple[float, float, tuple | None]:
    """``(sigma_E per unit gauge noise, slow gain g, error-noise system)`` of one axis of a 2-DOF law.

    Linearised at rest (motors stuck): ``u_hat = phi_e - v / Ka`` and ``v = (C'(z) + w2) e`` (static law
    (18): ``v = lambda_p e + lambda_v D(z) e``), so gauge noise ``n`` reaches ``E`` as
    ``T(z) n = (1 - (C'(z) + w2) / Ka) n`` and a motor displacement as ``-(C'(1) + w2) / Ka``.
    Motor control only: ``u_hat = theta*``, no noise, ``g = 1``.
    """
    Ka = robot.Ka
    if name == "motor-only":
        return 0.0, 1.0, None
    if static_gains is not None:
        lp, lv = static_gains
        c = 2.0 / sample_time
        # lambda_v s/(1 + tau s) by Tustin: lambda_v c (z - 1)/((1 + tau c) z - (1 - tau c))
        a = (velocity_tau * c - 1.0) / (velocity_tau * c + 1.0)
        g0 = lv * c / (1.0 + velocity_tau * c)
        # y = g0 (z - 1)/(z - a) e = g0 + g0 (a - 1)/(z - a) e
        A, B, C, D = np.array([[a]]), np.array([1.0]), np.array([g0 * (a - 1.0)]), g0
        T = (A, B, -C / Ka, 1.0 - (D + lp) / Ka)
        return math.sqrt(_h2_squared(*T)), lp / Ka, T
    if outer is None:
        raise ControllerError(f"noise_gains: law {name!r} has neither an outer realisation nor static gains")
    d = outer.discrete
    T = (d.A, d.B, -d.C / Ka, float(1.0 - (float(d.D) + w2) / Ka))
    dc = d.dc_gain
    return math.sqrt(_h2_squared(*T)), (w2 + (0.0 if math.isinf(dc) else dc)) / Ka, T


def remedy_designs(name: str, robot: Robot2Dof, inner: tuple[InnerLoopDesign, InnerLoopDesign],
                   outer: RealisedOuter | None, w2: float, static_gains: tuple[float, float] | None,
                   velocity_tau: float, sample_time: float, *, gauge_noise: float | tuple[float, float],
                   static_error_limit: float,
                   dead_zone: tuple[float | None, float | None] = (None, None),
                   gain_scale: tuple[float | None, float | None] = (None, None)) -> tuple[DeadZoneDesign, ...]:
    """The friction remedy of both motors of a 2-DOF law (`controller.design.friction_cycle`).

    Parameters
    ----------
    name : str
        Law name (``motor-only`` has no noise at the error).
    robot : Robot2Dof
        The controller's model (Coulomb frictions, encoder resolution).
    inner : pair of InnerLoopDesign
    outer : RealisedOuter or None
        The deployed ``C'(z)`` at the target the robot holds.
    w2 : float
        ``D_c0`` at that target.
    static_gains : (lambda_p, lambda_v) or None
        The static law (18) of ``hpf``.
    velocity_tau, sample_time : float
    gauge_noise : float or (float, float)
        Standard deviation of the strain-gauge noise assumed [rad, tip-angle units], one value or one
        per gauge (sg1 reaches motor 1, sg2 motor 2: the outer law acts per axis).
    static_error_limit : float
        Static positioning error accepted [rad].
    dead_zone, gain_scale : pairs of float or None
        Fixed values (None: designed).
    """
    sigma_per_unit, g, T = noise_gains(name, robot, outer, w2, static_gains, velocity_tau, sample_time)
    noise = (gauge_noise, gauge_noise) if isinstance(gauge_noise, (int, float)) else tuple(gauge_noise)
    out = []
    for i, (pid, coulomb) in enumerate(zip(inner, (robot.coulomb1, robot.coulomb2))):
        sigma_e = noise[i] * sigma_per_unit
        sigma_q = 0.0
        if T is not None and noise[i] > 0.0:
            sigma_q = noise[i] * math.sqrt(_h2_squared(*_series(T, _command_noise_system(pid, sample_time))))
        m = MotorFriction(inner=pid, coulomb=coulomb, resolution=robot.encoder_resolution, sample_time=sample_time,
                          slow_gain=g, noise_sigma=sigma_e, noise_command_sigma=sigma_q, name=f"motor {i + 1}")
        out.append(design_dead_zone(m, static_error_limit=static_error_limit, dead_zone=dead_zone[i],
                                    gain_scale=gain_scale[i]))
    return tuple(out)


def remedy_summary(designs: tuple[DeadZoneDesign, ...]) -> dict[str, Any]:
    """Plain data of both motors' designs (for the CLI)."""
    return {d.motor.replace(" ", ""): d.as_dict() for d in designs}
