"""Control laws selected by name (what a scenario writes): `make_law` and `available`.

==============  =====  ==================================================================================
name            robot  law
==============  =====  ==================================================================================
``foc``         2-DOF  nested loop, FOC (56) ``K s^alpha/(1+rho s)^2`` realised as (67) (``realisation``)
``foc-dz``      2-DOF  ``foc`` with the friction remedy of Sec. VI-G on both inner loops (``dead_zone="auto"``)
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
  ``C'(s)`` (`controller.design.outer.design_outer`, the FOC realised by ``realisation`` over
  ``realisation_band`` with ``realisation_order``) is tuned once, at ``design_attitude`` (default 0:
  ``w^2 = 222.1`` from Table II, the printed (55) has 222.6), which gives C'(s) = 2.761 s^1.439,
  9.883 s, 10.28 s, 6.625 s (1 + 0.0613 s) for (56)-(59) (printed: 2.748 s^1.44, 9.81 s, 10.2 s,
  6.6065 s (1 + 0.0613 s); the numbers here are checked against the design by
  ``tests/controller/test_laws_registry.py``), and only ``D_c0`` follows each target, as Sec. VI-G does
  ("for phi20* = pi/8 they are C(s) = C'(s) + 215.25"); ``design_attitude = None`` re-tunes ``C'(s)``
  for every target instead. It is discretised at Ts by Tustin with a fitted correction of the bilinear
  map's frequency warping (`controller.fractional.warp_correction`), as a cascade of sections built
  from its zeros and poles (`controller.deployment.realise_outer`), and refused when the discrete
  response misses 0.5 dB / 3 deg from 0.01 rad/s to 0.8 x Nyquist, its DC gain differs or its gain at
  Nyquist exceeds twice the continuous one (`controller.fractional.discretisation`); one realisation per target attitude of the trajectory,
  built at construction and switched in when each move starts.
* Inner loops: `controller.design.inner_loop.design_inner_loop` with ``p = -60`` (``eps = 1/60``),
  discretised by Tustin per partial fraction (`controller.laws.filters.InnerLoopPid`).
* ``hpf``: gains from `controller.design.highpass.design_static_gains` (``lambda1,2 = w_c^2 cos
  phi_m = 136.8``, ``lambda3,4 = w_c sin phi_m = 18.8``: the paper's published values, reproduced from
  (70 deg, 20 rad/s)) and ``H_hp = 1 - Butterworth_3(0.5 rad/s)`` =
  ``(s^3+s^2+0.5 s)/(s^3+s^2+0.5 s+0.125)`` (Sec. VI-F), applied to the measured torques before the
  estimator (11); the inner loop's coupling-torque compensation uses the unfiltered torques.
* Friction remedy (paper 1 Sec. VI-G, every 2-DOF law; ``foc-dz`` is ``foc`` with ``dead_zone="auto"``):
  ``dead_zone`` ahead of each inner PID's integral action and ``gain_scale`` on its gains, designed by
  `controller.design.friction_cycle` from the motor model, Table I's Coulomb friction, the encoder
  resolution, Ts and the gauge noise ``dead_zone_noise`` (default 5e-4 rad on both gauges, the
  experiment's; ``[5e-4, 0]`` for Fig. 9's noise on sg1 only) within ``static_error_limit`` (PD (65)'s
  6e-3 rad); `remedy` returns the design of both motors.
* 1-DOF ``pd``: at the D^alpha's specifications (60 deg, 30 rad/s) no stabilising PD exists (paper 2
  Theorem 3, (54)); the comparator's default crossover is therefore ``w_c0 = 20 rad/s``.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import logging
import math
from collections.abc import Callable
from typing import Any

from controller.design.outer import OuterDesign
from controller.errors import ControllerError, DesignError
from controller.law import ControlLaw
from controller.laws.force_1dof import Force1DofLaw
from controller.laws.nested_2dof import Nested2DofLaw, OuterRealisation, StaticGains
from controller.laws.robots import Robot1Dof, Robot2Dof
from controller.trajectory import RestToRestTrajectory

logger = logging.getLogger(__name__)

__all__ = ["available", "default_parameters", "default_trajectory", "make_law", "outer_design", "remedy",
           "LAWS_2DOF", "LAWS_1DOF", "VARIANTS"]

LAWS_2DOF: tuple[str, ...] = ("foc", "foc-dz", "ioc57", "ioc58", "ioc59", "pd65", "hpf", "motor-only")
#: Laws that are another law with different defaults: name -> (law, default overrides).
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {"foc-dz": ("foc", {"dead_zone": "auto"})}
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
    "realisation_band": None,   # FOC: band of interest [lo, hi] rad/s of the realisation (None: (66)'s [1, 300])
    "realisation_order": None,  # FOC: order of R(s) ~ s^(alpha - 1) (None: invfreqs 3, oustaloup 7, refined 9)
    "dead_zone": None,      # inner loops: None/"off"/0, "auto" (designed), a width [rad] or [motor 1, motor 2]
    "gain_scale": None,     # inner loops: factor on the PID gains (None: 1, or the designed one with "auto")
    "dead_zone_noise": 5e-4,    # gauge noise sigma [rad] the "auto" remedy assumes (Fig. 9); or [sg1, sg2]
    "static_error_limit": 6e-3,  # static error [rad] the remedy may cost at most: PD (65)'s 6e-3 (Sec. VI-G)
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
        raise ControllerError(f"unknown control law {name!r}{_did_you_mean(name, available())}: choose one of "
                              f"{', '.join(available())}")
    if robot is not None and _robot_kind(robot) != kind:
        raise ControllerError(
            f"control law {name!r} is for the {kind} robot, not {robot!r} "
            f"(2-DOF laws: {', '.join(LAWS_2DOF)}; 1-DOF laws: {', '.join(LAWS_1DOF)})"
        )
    if kind == "2dof":
        base, defaults = VARIANTS.get(name, (name, {}))
        params, model = _split(name, {**defaults, **overrides}, _PARAMS_2DOF, Robot2Dof)
        return _make_2dof(base, model, params, 0.002 if sample_time is None else float(sample_time),
                          trajectory, label=name)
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


def _did_you_mean(word: str, choices: Any) -> str:
    """`` (did you mean 'x'?)`` for a near miss among ``choices``, else empty."""
    close = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _hashable(value: Any) -> Any:
    """Lists (from TOML or JSON) as tuples, so that parameters can key the caches."""
    if isinstance(value, (list, tuple)):
        return tuple(_hashable(v) for v in value)
    return value


def _split(name: str, overrides: dict[str, Any], defaults: dict[str, Any], robot_cls: type) -> tuple[dict, Any]:
    robot_fields = set(robot_cls.field_names())
    unknown = sorted(set(overrides) - set(defaults) - robot_fields)
    if unknown:
        known = [*defaults, *robot_cls.field_names()]
        hints = "".join(_did_you_mean(k, known) for k in unknown)
        raise ControllerError(
            f"control law {name!r}: unknown parameter(s) {', '.join(unknown)}{hints}; allowed: {', '.join(known)}"
        )
    params = dict(defaults)
    params.update({k: _hashable(v) for k, v in overrides.items() if k in defaults})
    model = robot_cls(**{k: v for k, v in overrides.items() if k in robot_fields})
    return params, model


def _pair(value: Any, what: str) -> tuple[Any, Any]:
    if isinstance(value, tuple):
        if len(value) != 2:
            raise ControllerError(f"{what} = {list(value)!r}: give one value or one per motor [motor 1, motor 2]")
        return value[0], value[1]
    return value, value


def _number(value: Any, what: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0 \
            or (positive and value == 0):
        raise ControllerError(f"{what} = {value!r}: give a {'positive' if positive else 'non-negative'} number")
    return float(value)


def _make_2dof(name: str, r: Robot2Dof, prm: dict[str, Any], Ts: float,
               trajectory: RestToRestTrajectory | None, label: str | None = None) -> Nested2DofLaw:
    from controller.design.inner_loop import design_inner_loop

    traj = default_trajectory("2dof") if trajectory is None else trajectory
    p = float(prm["p"])
    inner = (design_inner_loop(r.J1, r.v1, r.gain1, p), design_inner_loop(r.J2, r.v2, r.gain2, p))
    common = dict(robot=r, trajectory=traj, inner=inner, sample_time=Ts,
                  velocity_tau=float(prm["velocity_tau"]),
                  linearisation_angle=str(prm["linearisation_angle"]), name=label or name)
    static: tuple[float, float] | None = None
    extra: dict[str, Any] = {}
    if name == "hpf":
        from controller.design.highpass import design_static_gains, highpass_filter

        lp, lv = design_static_gains(float(prm["phi_m_deg"]), float(prm["w_c"]))
        lp = lp if prm["lambda_pos"] is None else float(prm["lambda_pos"])
        lv = lv if prm["lambda_vel"] is None else float(prm["lambda_vel"])
        h_hp = highpass_filter()
        static = (lp, lv)
        extra = dict(static_gains=StaticGains((lp, lp), (lv, lv)),
                     torque_highpass=(list(h_hp.num[0][0]), list(h_hp.den[0][0])))
    elif name != "motor-only":
        extra = dict(outer=_outer_factory(name, prm, Ts, r))
    dz, ks = _remedy(name, prm, r, inner, static, Ts, traj)
    return Nested2DofLaw(**common, **extra, dead_zone=dz, gain_scale=ks)


def _remedy(name: str, prm: dict[str, Any], r: Robot2Dof, inner: tuple, static: tuple[float, float] | None,
            Ts: float, traj: RestToRestTrajectory) -> tuple[tuple[float, float], tuple[float, float]]:
    """Dead zones and gain scales of the two inner PIDs from ``dead_zone`` / ``gain_scale``."""
    dz_raw = _pair(prm["dead_zone"], "dead_zone")
    ks_raw = _pair(prm["gain_scale"], "gain_scale")
    auto = [v == "auto" for v in dz_raw]
    for v in dz_raw:
        if v not in (None, "off", "auto") and not isinstance(v, (int, float)):
            raise ControllerError(f"dead_zone = {prm['dead_zone']!r}: give 'auto', 'off', a width in rad or "
                                  "[motor 1, motor 2]")
    fixed_k = tuple(None if k is None else _number(k, "gain_scale", positive=True) for k in ks_raw)
    if not any(auto):
        dz = tuple(0.0 if v in (None, "off") else _number(v, "dead_zone") for v in dz_raw)
        return (dz[0], dz[1]), (1.0 if fixed_k[0] is None else fixed_k[0], 1.0 if fixed_k[1] is None else fixed_k[1])
    designs = remedy_designs_for(name, prm, r, inner, static, Ts, traj,
                                 dead_zone=tuple(None if a else (0.0 if v in (None, "off") else _number(v, "dead_zone"))
                                                 for a, v in zip(auto, dz_raw)),
                                 gain_scale=fixed_k)
    for d in designs:
        if not d.meets_limit:
            raise DesignError(f"{name} {d.motor}: the friction remedy's static error bound {d.static_error_bound:.3g} rad "
                              f"(dead zone {d.dead_zone:.3g} rad) exceeds static_error_limit = "
                              f"{d.static_error_limit:.3g} rad by {d.static_error_bound - d.static_error_limit:.3g} rad: "
                              "raise the limit, or design for less noise (dead_zone_noise)")
        if not d.vanishes:
            logger.warning("%s %s: %s", name, d.motor, "; ".join(d.notes))
    return (designs[0].dead_zone, designs[1].dead_zone), (designs[0].gain_scale, designs[1].gain_scale)


def remedy_designs_for(name: str, prm: dict[str, Any], r: Robot2Dof, inner: tuple,
                       static: tuple[float, float] | None, Ts: float, traj: RestToRestTrajectory,
                       dead_zone: tuple = (None, None), gain_scale: tuple = (None, None)) -> tuple:
    """`controller.deployment.remedy_designs` for a law as the registry builds it (held at the last target)."""
    from controller.deployment import remedy_designs

    realised, w2 = None, 0.0
    phi20 = float(traj.targets()[-1][1])
    if name not in ("hpf", "motor-only"):
        *_, w2, realised = _realised_outer(name, tuple(sorted(prm.items())), r, phi20, Ts)
    noise = tuple(_number(v, "dead_zone_noise") for v in _pair(prm["dead_zone_noise"], "dead_zone_noise"))
    return remedy_designs(name, r, inner, realised, w2, static, float(prm["velocity_tau"]), Ts,
                          gauge_noise=noise,
                          static_error_limit=_number(prm["static_error_limit"], "static_error_limit", positive=True),
                          dead_zone=dead_zone, gain_scale=gain_scale)


def remedy(name: str = "foc", *, sample_time: float = 0.002, trajectory: RestToRestTrajectory | None = None,
           **overrides: Any) -> tuple:
    """The friction remedy (`controller.design.friction_cycle.DeadZoneDesign` per motor) of a 2-DOF law.

    ``dead_zone`` / ``gain_scale`` given as numbers are evaluated instead of designed; everything
    else as for `make_law` (the design holds the trajectory's last target).
    """
    from controller.design.highpass import design_static_gains
    from controller.design.inner_loop import design_inner_loop

    base, defaults = VARIANTS.get(name, (name, {}))
    if base not in LAWS_2DOF:
        raise ControllerError(f"remedy: {name!r} is not a 2-DOF law ({', '.join(LAWS_2DOF)})")
    prm, r = _split(name, {**defaults, **overrides}, _PARAMS_2DOF, Robot2Dof)
    traj = default_trajectory("2dof") if trajectory is None else trajectory
    p = float(prm["p"])
    inner = (design_inner_loop(r.J1, r.v1, r.gain1, p), design_inner_loop(r.J2, r.v2, r.gain2, p))
    static = None
    if base == "hpf":
        lp, lv = design_static_gains(float(prm["phi_m_deg"]), float(prm["w_c"]))
        static = (lp if prm["lambda_pos"] is None else float(prm["lambda_pos"]),
                  lv if prm["lambda_vel"] is None else float(prm["lambda_vel"]))
    dz = tuple(None if v in (None, "auto") else (0.0 if v == "off" else _number(v, "dead_zone"))
               for v in _pair(prm["dead_zone"], "dead_zone"))
    ks = tuple(None if k is None else _number(k, "gain_scale", positive=True)
               for k in _pair(prm["gain_scale"], "gain_scale"))
    return remedy_designs_for(base, prm, r, inner, static, float(sample_time), traj, dead_zone=dz, gain_scale=ks)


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
    base, defaults = VARIANTS.get(name, (name, {}))
    if base in ("hpf", "motor-only"):
        return None
    prm, r = _split(name, {**defaults, **overrides}, _PARAMS_2DOF, Robot2Dof)
    return _deployed_outer(base, prm, r, float(phi20))


def _deployed_outer(name: str, prm: dict[str, Any], r: Robot2Dof, phi20: float) -> OuterDesign:
    from controller.design.attitude import omega2

    tuned_at = phi20 if prm["design_attitude"] is None else float(prm["design_attitude"])
    band = prm["realisation_band"]
    design = _tuned_outer(name, float(prm["phi_m_deg"]), float(prm["w_c"]), -1.0 / float(prm["p"]), float(prm["rho"]),
                          str(prm["realisation"]), r.Ka, r.Kg, tuned_at,
                          None if band is None else tuple(float(x) for x in _pair(band, "realisation_band")),
                          prm["realisation_order"])
    return dataclasses.replace(design, w2=omega2(phi20, r.Ka, r.Kg), phi20=phi20)


@functools.lru_cache(maxsize=64)
def _tuned_outer(name: str, phi_m_deg: float, w_c: float, eps: float, rho: float, realisation: str, Ka: float,
                 Kg: float, tuned_at: float, band: tuple[float, float] | None = None,
                 order: int | None = None) -> OuterDesign:
    """`design_outer` for one specification (cached: a campaign builds the same law for every run,
    and the FOC's realisation fit is the costly part; `OuterDesign` is immutable)."""
    from controller.design.attitude import AttitudeRobot, omega2
    from controller.design.outer import DEFAULT_BAND, design_outer

    return design_outer(name, phi_m_deg=phi_m_deg, w_c=w_c, eps=eps, rho=rho, w2=omega2(tuned_at, Ka, Kg),
                        phi20=tuned_at, robot=AttitudeRobot.from_constants(Ka, Kg), realisation=realisation,
                        realisation_band=DEFAULT_BAND if band is None else band, realisation_order=order)


def _outer_factory(name: str, prm: dict[str, Any], Ts: float, r: Robot2Dof) -> Callable[[float], OuterRealisation]:
    key = tuple(sorted(prm.items()))

    def factory(phi20: float) -> OuterRealisation:
        A, B, C, D, w2, _ = _realised_outer(name, key, r, float(phi20), Ts)
        return OuterRealisation(A=A.copy(), B=B.copy(), C=C.copy(), D=D.copy(), w2=w2, phi20=phi20)

    return factory


@functools.lru_cache(maxsize=64)
def _realised_outer(name: str, key: tuple, r: Robot2Dof, phi20: float, Ts: float) -> tuple:
    """``(A, B, C, D, w2, RealisedOuter)`` of the deployed discrete outer controller (cached).

    ``C'(s)`` is discretised as a cascade of sections from its factors and checked against the
    continuous controller (`controller.deployment.realise_outer`): a realisation whose discrete response
    misses the bounds is refused with a `RealisationError` that says by how much.
    """
    from controller.deployment import realise_outer
    from controller.fractional import state_space_realisation

    prm = dict(key)
    design = _deployed_outer(name, prm, r, phi20)
    realised = realise_outer(design, Ts, method=str(prm["method"]), prewarp=bool(prm["prewarp"]),
                             tau_d=None if prm["tau_d"] is None else float(prm["tau_d"]))
    A, B, C, D = state_space_realisation(realised.discrete)
    return A, B, C, D, float(design.w2), realised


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

