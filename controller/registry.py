"""Control laws selected by name (what a scenario writes): `make_law` and `available`.

==============  =====  ==================================================================================
name            robot  law
==============  =====  ==================================================================================
``foc``         2-DOF  nested loop, FOC (56) ``K s^alpha/(1+rho s)^2`` realised as (67) (``realisation``)
``ioc57``       2-DOF  ideal derivative (57) ``K s``, realised as ``K s/(1 + tau_d s)``, ``tau_d = Ts``
``ioc58``       2-DOF  real derivative (58)
``ioc59``       2-DOF  real derivative + phase lead (59)
``pd65``        2-DOF  PD (65) ``(Kp + Kv s)/(1+rho s)^2`` (violates ``C'(0) = 0``: keeps an offset error)
``hpf``         2-DOF  static law (18) with a high-pass filter on the torques (Sec. VI-F)
``motor-only``  2-DOF  inner loops tracking ``theta*`` (15), no link feedback
``dalpha``      1-DOF  D^alpha (43)/(70) ``k_f s^alpha/(1+mu s)^2``, Grunwald-Letnikov (72)-(73)
``pd``          1-DOF  PD comparator (42) ``(k_d s + k_p)/(1+mu s)^2`` tuned by (47)
==============  =====  ==================================================================================

Every design number is computed by `controller.design` from the specifications (defaults: the
papers' values) and the controller's robot model (`controller.laws.robots`), whose fields can also be
overridden by keyword (model-mismatch studies). Unknown keywords raise `ControllerError` listing the
allowed ones.

Defaults worth knowing:

* ``V_s``: 1.2 V for both robots (paper 2 Table 2; paper 1 gives no saturation, and its motor sets
  are the same PMA-5A units: see `controller.laws.robots`).
* 2-DOF ``D_c0 = w^2(phi20*) I`` is computed by (45) from the robot model (``Ka``, ``Kg``), not the
  rounded constants of (55), so the offset-rejection condition (39) holds for the modelled robot.
  ``C'(s)`` (`controller.design.outer.design_outer`, the FOC realised by ``realisation``) is tuned
  once, at ``design_attitude`` (default 0: ``w^2 = 222.6``, which reproduces the printed (56)-(59):
  2.753 s^1.439, 9.86 s, 10.25 s, 6.6065 s (1 + 0.0613 s)), and only ``D_c0`` follows each target,
  as Sec. VI-G does ("for phi20* = pi/8 they are C(s) = C'(s) + 215.25"); ``design_attitude = None``
  re-tunes ``C'(s)`` for every target instead. It is discretised at Ts by Tustin pre-warped at
  ``w_c`` (`controller.fractional.discretise`) and run as the balanced state space of
  `controller.fractional.state_space_realisation`; one realisation per target attitude of the
  trajectory, built at construction and switched in when each move starts.
* Inner loops: `controller.design.inner_loop.design_inner_loop` with ``p = -60`` (``eps = 1/60``),
  discretised by Tustin per partial fraction (`controller.laws.filters.InnerLoopPid`).
* ``hpf``: gains from `controller.design.highpass.design_static_gains` (``lambda1,2 = w_c^2 cos
  phi_m = 136.8``, ``lambda3,4 = w_c sin phi_m = 18.8``: the paper's published values, reproduced from
  (70 deg, 20 rad/s)) and ``H_hp = 1 - Butterworth_3(0.5 rad/s)`` =
  ``(s^3+s^2+0.5 s)/(s^3+s^2+0.5 s+0.125)`` (Sec. VI-F), applied to the measured torques before the
  estimator (11); the inner loop's coupling-torque compensation uses the unfiltered torques.
* 1-DOF ``pd``: at the D^alpha's specifications (60 deg, 30 rad/s) no stabilising PD exists (paper 2
  Theorem 3, (54)); the comparator's default crossover is therefore ``w_c0 = 20 rad/s``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import Any

import control
import numpy as np

from controller.design.outer import OuterDesign
from controller.errors import ControllerError
from controller.law import ControlLaw
from controller.laws.force_1dof import Force1DofLaw
from controller.laws.nested_2dof import Nested2DofLaw, OuterRealisation, StaticGains
from controller.laws.robots import Robot1Dof, Robot2Dof
from controller.trajectory import RestToRestTrajectory

__all__ = ["available", "default_parameters", "default_trajectory", "make_law", "LAWS_2DOF", "LAWS_1DOF"]

LAWS_2DOF: tuple[str, ...] = ("foc", "ioc57", "ioc58", "ioc59", "pd65", "hpf", "motor-only")
LAWS_1DOF: tuple[str, ...] = ("dalpha", "pd")

ROBOT_NAMES: dict[str, str] = {
    "2dof": "2dof", "flexlink2dof": "2dof", "paper1": "2dof",
    "1dof": "1dof", "flexlink1dof": "1dof", "paper2": "1dof",
}

_PARAMS_2DOF: dict[str, Any] = {
    "phi_m_deg": 70.0,      # phase margin specification [deg]
    "w_c": 20.0,            # gain crossover specification [rad/s]
    "p": -60.0,             # inner-loop pole (eps = -1/p)
    "rho": 0.01,            # controller low-pass time constant [s]
    "realisation": "invfreqs",  # FOC realisation of s^alpha
    "method": "tustin",     # discretisation of C'(s)
    "prewarp": True,        # Tustin pre-warped at w_c
    "tau_d": None,          # ioc57 dirty-derivative time constant [s] (default Ts)
    "velocity_tau": 0.01,   # tip-rate filtered derivative [s]
    "linearisation_angle": "estimate",  # tip angle in mu^-1 of (16): estimate (derivation) or reference (as printed)
    "design_attitude": 0.0,  # phi20 [rad] C'(s) is tuned at (paper: 0 -> (56)-(59)); None: re-tune per target
    "lambda_pos": None,     # hpf: lambda1,2 (default w_c^2 cos phi_m)
    "lambda_vel": None,     # hpf: lambda3,4 (default w_c sin phi_m)
}
_PARAMS_1DOF: dict[str, Any] = {
    "phi_m_deg": 60.0,      # free-motion phase margin phi0 [deg]
    "w_c0": None,           # free-motion crossover [rad/s] (30 for dalpha, 20 for pd)
    "p": -60.0,             # inner-loop pole
    "mu": 0.01,             # controller filter (1 + mu s)^-2 [s]
    "alpha_decimals": 1,    # alpha rounded as in (70) (1.6); None keeps the exact value
    "memory": 500,          # Grunwald-Letnikov short memory N
    "torque_ref": 0.1,      # commanded coupling torque [N m]
    "gamma": 0.02,          # contact-detection threshold (67) [N m]
    "window": 0.25,         # steady-state window Delta of (68) [s]
    "Lambda": 0.02,         # threshold of (68)
    "force_tolerance": 0.005,
    "max_refinements": 10,
}


def available() -> list[str]:
    """Names accepted by `make_law` (2-DOF first, then 1-DOF)."""
    return [*LAWS_2DOF, *LAWS_1DOF]


def default_parameters(robot: str) -> dict[str, Any]:
    """The design parameters `make_law` uses when no override is given (a copy).

    Parameters
    ----------
    robot : str
        ``"2dof"`` (paper 1) or ``"1dof"`` (paper 2), or one of their aliases.
    """
    kind = _robot_kind(robot)
    return dict(_PARAMS_2DOF if kind == "2dof" else _PARAMS_1DOF)


def default_trajectory(robot: str) -> RestToRestTrajectory:
    """The default scenario's tip trajectory.

    * 2-DOF: from ``(0, 0)`` to ``(0.3, pi/8)`` rad (paper 1's experiments end at ``phi20* = pi/8``)
      in 1.5 s starting at 0.5 s.
    * 1-DOF: from 0 to 0.8 rad in 2 s starting at 0.2 s, aimed through an object placed at 0.3 rad
      (the force control takes over when the commanded torque is reached).
    """
    kind = _robot_kind(robot)
    if kind == "2dof":
        return RestToRestTrajectory((0.0, 0.0), [((0.3, math.pi / 8), 0.5, 1.5)])
    return RestToRestTrajectory((0.0,), [((0.8,), 0.2, 2.0)])


def make_law(
    name: str,
    *,
    robot: str | None = None,
    sample_time: float | None = None,
    trajectory: RestToRestTrajectory | None = None,
    **overrides: Any,
) -> ControlLaw:
    """Build the control law ``name`` with the papers' defaults, overridable by keyword.

    Parameters
    ----------
    name : str
        One of `available`.
    robot : str, optional
        ``"2dof"`` / ``"1dof"`` (aliases ``flexlink2dof``, ``paper1``, ``flexlink1dof``, ``paper2``);
        default: the robot the law is for. A mismatch raises.
    sample_time : float, optional
        Ts [s]; default 2 ms (2-DOF, paper 1) or 1 ms (1-DOF, paper 2).
    trajectory : RestToRestTrajectory, optional
        Tip reference; default `default_trajectory`.
    **overrides
        Design parameters (see the module tables ``_PARAMS_2DOF``, ``_PARAMS_1DOF``) and robot-model
        fields (`Robot2Dof`, `Robot1Dof`), e.g. ``phi_m_deg=60``, ``V_s=5``, ``kappa=0.6``.

    Raises
    ------
    ControllerError
        Unknown name or keyword, or a robot that does not match the law.
    """
    if name in LAWS_2DOF:
        kind = "2dof"
    elif name in LAWS_1DOF:
        kind = "1dof"
    else:
        raise ControllerError(f"unknown control law {name!r}: choose one of {', '.join(available())}")
    if robot is not None and _robot_kind(robot) != kind:
        raise ControllerError(
            f"control law {name!r} is for the {kind} robot, not {robot!r} "
            f"(2-DOF laws: {', '.join(LAWS_2DOF)}; 1-DOF laws: {', '.join(LAWS_1DOF)})"
        )
    if kind == "2dof":
        params, model = _split(name, overrides, _PARAMS_2DOF, Robot2Dof)
        return _make_2dof(name, model, params, 0.002 if sample_time is None else float(sample_time),
                          trajectory)
    params, model = _split(name, overrides, _PARAMS_1DOF, Robot1Dof)
    return _make_1dof(name, model, params, 0.001 if sample_time is None else float(sample_time), trajectory)


# -- internals -------------------------------------------------------------------------------------
def _robot_kind(robot: str) -> str:
    try:
        return ROBOT_NAMES[robot.lower()]
    except KeyError:
        raise ControllerError(
            f"unknown robot {robot!r}: choose one of {', '.join(sorted(ROBOT_NAMES))}"
        ) from None


def _split(name: str, overrides: dict[str, Any], defaults: dict[str, Any], robot_cls: type) -> tuple[dict, Any]:
    robot_fields = set(robot_cls.field_names())
    unknown = sorted(set(overrides) - set(defaults) - robot_fields)
    if unknown:
        allowed = ", ".join([*defaults, *robot_cls.field_names()])
        raise ControllerError(
            f"control law {name!r}: unknown parameter(s) {', '.join(unknown)}; allowed: {allowed}"
        )
    params = dict(defaults)
    params.update({k: v for k, v in overrides.items() if k in defaults})
    model = robot_cls(**{k: v for k, v in overrides.items() if k in robot_fields})
    return params, model


def _make_2dof(name: str, r: Robot2Dof, prm: dict[str, Any], Ts: float,
               trajectory: RestToRestTrajectory | None) -> Nested2DofLaw:
    from controller.design.inner_loop import design_inner_loop

    traj = default_trajectory("2dof") if trajectory is None else trajectory
    p = float(prm["p"])
    inner = (design_inner_loop(r.J1, r.v1, r.gain1, p), design_inner_loop(r.J2, r.v2, r.gain2, p))
    common = dict(robot=r, trajectory=traj, inner=inner, sample_time=Ts,
                  velocity_tau=float(prm["velocity_tau"]),
                  linearisation_angle=str(prm["linearisation_angle"]), name=name)
    if name == "motor-only":
        return Nested2DofLaw(**common)
    w_c = float(prm["w_c"])
    if name == "hpf":
        from controller.design.highpass import design_static_gains, highpass_filter

        lp, lv = design_static_gains(float(prm["phi_m_deg"]), w_c)
        lp = lp if prm["lambda_pos"] is None else float(prm["lambda_pos"])
        lv = lv if prm["lambda_vel"] is None else float(prm["lambda_vel"])
        h_hp = highpass_filter()
        return Nested2DofLaw(**common, static_gains=StaticGains((lp, lp), (lv, lv)),
                             torque_highpass=(list(h_hp.num[0][0]), list(h_hp.den[0][0])))
    return Nested2DofLaw(**common, outer=_outer_factory(name, prm, Ts, r))


def outer_design(name: str, phi20: float, **overrides: Any) -> OuterDesign | None:
    """The outer controller of 2-DOF law ``name`` as the law deploys it at target attitude ``phi20``.

    ``C'(s)`` tuned at the ``design_attitude`` (default 0, the printed (56)-(59)) and ``w2`` =
    ``omega^2(phi20)`` of (45) for ``D_c0``: the pair that `make_law` realises and that the
    stability and sensitivity analyses must use. None for ``hpf`` and ``motor-only`` (no ``C'(s)``).

    Parameters
    ----------
    name : str
        A 2-DOF law of `available`.
    phi20 : float
        Target attitude [rad].
    **overrides
        As for `make_law` (design parameters and robot-model fields).
    """
    if name not in LAWS_2DOF:
        raise ControllerError(f"outer_design: {name!r} is not a 2-DOF law ({', '.join(LAWS_2DOF)})")
    if name in ("hpf", "motor-only"):
        return None
    prm, r = _split(name, overrides, _PARAMS_2DOF, Robot2Dof)
    return _deployed_outer(name, prm, r, float(phi20))


def _deployed_outer(name: str, prm: dict[str, Any], r: Robot2Dof, phi20: float) -> OuterDesign:
    from controller.design.attitude import omega2

    tuned_at = phi20 if prm["design_attitude"] is None else float(prm["design_attitude"])
    design = _tuned_outer(name, float(prm["phi_m_deg"]), float(prm["w_c"]), -1.0 / float(prm["p"]), float(prm["rho"]),
                          str(prm["realisation"]), r.Ka, r.Kg, tuned_at)
    return dataclasses.replace(design, w2=omega2(phi20, r.Ka, r.Kg), phi20=phi20)


@functools.lru_cache(maxsize=64)
def _tuned_outer(name: str, phi_m_deg: float, w_c: float, eps: float, rho: float, realisation: str, Ka: float,
                 Kg: float, tuned_at: float) -> OuterDesign:
    """`design_outer` for one specification (cached: a campaign builds the same law for every run,
    and the FOC's realisation fit is the costly part; `OuterDesign` is immutable)."""
    from controller.design.attitude import AttitudeRobot, omega2
    from controller.design.outer import design_outer

    return design_outer(name, phi_m_deg=phi_m_deg, w_c=w_c, eps=eps, rho=rho, w2=omega2(tuned_at, Ka, Kg),
                        phi20=tuned_at, robot=AttitudeRobot.from_constants(Ka, Kg), realisation=realisation)


def _outer_factory(name: str, prm: dict[str, Any], Ts: float, r: Robot2Dof) -> Callable[[float], OuterRealisation]:
    key = tuple(sorted(prm.items()))

    def factory(phi20: float) -> OuterRealisation:
        A, B, C, D, w2 = _realised_outer(name, key, r, float(phi20), Ts)
        return OuterRealisation(A=A.copy(), B=B.copy(), C=C.copy(), D=D.copy(), w2=w2, phi20=phi20)

    return factory


@functools.lru_cache(maxsize=64)
def _realised_outer(name: str, key: tuple, r: Robot2Dof, phi20: float, Ts: float) -> tuple:
    """Discrete state space ``(A, B, C, D, w2)`` of the deployed outer controller (cached)."""
    from controller.fractional import discretise, state_space_realisation

    prm = dict(key)
    design = _deployed_outer(name, prm, r, phi20)
    tf = design.c_prime
    if _is_improper(tf):
        tf = design.realisable(Ts if prm["tau_d"] is None else float(prm["tau_d"]))
    prewarp = float(prm["w_c"]) if (prm["prewarp"] and prm["method"] == "tustin") else None
    A, B, C, D = state_space_realisation(discretise(tf, Ts, method=str(prm["method"]), prewarp=prewarp))
    return A, B, C, D, float(design.w2)


def _is_improper(tf: control.TransferFunction) -> bool:
    num = np.trim_zeros(np.asarray(tf.num[0][0], dtype=float), "f")
    den = np.trim_zeros(np.asarray(tf.den[0][0], dtype=float), "f")
    return len(num) > len(den)


def _make_1dof(name: str, r: Robot1Dof, prm: dict[str, Any], Ts: float,
               trajectory: RestToRestTrajectory | None) -> Force1DofLaw:
    from controller.design.force import OneDofRobot, design_dalpha, design_pd_equivalent
    from controller.design.inner_loop import design_inner_loop

    traj = default_trajectory("1dof") if trajectory is None else trajectory
    p = float(prm["p"])
    eps = -1.0 / p
    inner = design_inner_loop(r.J, r.v, r.gain, p)
    model = OneDofRobot(l=r.l, m=r.m, c=r.c, v0_over_m=r.v0 / r.m)
    mu = float(prm["mu"])
    den = [mu * mu, 2.0 * mu, 1.0]
    if name == "dalpha":
        from controller.fractional import GrunwaldLetnikovFilter

        w_c0 = 30.0 if prm["w_c0"] is None else float(prm["w_c0"])
        d = design_dalpha(w_c0=w_c0, phi_m_deg=float(prm["phi_m_deg"]), mu=mu, eps=eps, robot=model,
                          alpha_decimals=prm["alpha_decimals"])
        num = [d.k_f]
        derivative = GrunwaldLetnikovFilter(d.alpha, Ts, memory=int(prm["memory"]), prefill=True)
    else:
        w_c0 = 20.0 if prm["w_c0"] is None else float(prm["w_c0"])
        d = design_pd_equivalent(w_c0=w_c0, phi_m_deg=float(prm["phi_m_deg"]), mu=mu, eps=eps, robot=model)
        if not d.exists:
            raise ControllerError(f"control law 'pd' at w_c0 = {w_c0} rad/s: {d.reason}")
        num = [d.k_d, d.k_p]
        derivative = None
    return Force1DofLaw(
        robot=r, trajectory=traj, inner=inner, sample_time=Ts, gain_num=num, gain_den=den,
        derivative=derivative, torque_ref=float(prm["torque_ref"]), gamma=float(prm["gamma"]),
        window=float(prm["window"]), Lambda=float(prm["Lambda"]),
        force_tolerance=float(prm["force_tolerance"]), max_refinements=int(prm["max_refinements"]),
        prefilter_eps=eps, name=name,
    )

