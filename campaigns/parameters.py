"""The registry of campaign parameters: names, physical ranges, and how each maps onto a run.

Every key a campaign file may set (in ``[base]``, ``[grid]`` or ``[sample]``) is a `Parameter`
here. A parameter either

* sets FMU start values of the built-in system (``cosim/systems/flexlink{1,2}dof.toml``),
* adds a keyword override of the control law (`controller.registry.make_law`), or
* changes the scenario itself (controller name, trajectory, duration, Ts, seed).

`RunSetup` collects the effect of all parameters of one run; `build_setup` applies a full
parameter dictionary to it. Unknown names and out-of-range values raise `CampaignSpecError`
naming the key, the allowed range and, for a typo, the closest valid names.

Disturbances are given in tip-angle units [rad] (paper 1 eq. (25), ``disturbance_unit = 1`` of
the StrainGauge FMU) on the azimuth gauge ``sg1`` of the 2-DOF robot (``disturbance_gauge``
selects ``sg2``) and on the gauge ``sg`` of the 1-DOF robot. ``kappa`` changes the plant's link
stiffness only: the gauge's conversion constant and the controller's model keep the nominal
value (a calibration/model mismatch, which is what a robustness study wants); use
``law.kappa`` to change the controller's model too.
"""

from __future__ import annotations

import difflib
import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from campaigns.errors import CampaignSpecError

ROBOTS: tuple[str, ...] = ("2dof", "1dof")
LAWS: dict[str, tuple[str, ...]] = {
    "2dof": ("foc", "foc-dz", "ioc57", "ioc58", "ioc59", "pd65", "hpf", "motor-only"),
    "1dof": ("dalpha", "pd"),
}
#: Prefix of free-form control-law overrides (``law.phi_m_deg = 60``), checked by `make_law`.
LAW_PREFIX = "law."

#: Nominal Coulomb friction torques of the plant FMUs [N m] (paper 1 Table I, paper 2 Table 2).
COULOMB_2DOF = (0.144, 0.126)
COULOMB_1DOF = 0.12


@dataclass
class RunSetup:
    """Everything one run needs, as produced by the parameters.

    Attributes
    ----------
    robot : str
        ``"2dof"`` or ``"1dof"``.
    controller : str
        Control-law name (`controller.registry`).
    duration : float
        Run length [s].
    Ts : float
        Sampling period = communication step [s].
    starts : dict of str to object
        FMU start values ``"instance.variable" -> value``.
    law : dict of str to object
        Keyword overrides for `controller.registry.make_law`.
    trajectory : dict of str to float
        ``target1``, ``target2`` (2-DOF), ``move_start``, ``move_duration``.
    seed : int
        Noise seed.
    ramp : tuple of float or None
        ``(start, end)`` of the disturbance ramp [s] (for the ramp-error metric).
    """

    robot: str
    controller: str = ""
    duration: float = 5.0
    Ts: float = 0.002
    starts: dict[str, Any] = field(default_factory=dict)
    law: dict[str, Any] = field(default_factory=dict)
    trajectory: dict[str, float] = field(default_factory=dict)
    seed: int = 1
    ramp: tuple[float, float] | None = None
    gauge: str = "sg1"
    ramp_gauge: str = ""
    ss_window: float = 1.0


@dataclass(frozen=True)
class Parameter:
    """One campaign parameter.

    Attributes
    ----------
    name : str
        Key in campaign files.
    kind : str
        ``"float"``, ``"int"``, ``"bool"``, ``"choice"`` or ``"path"``.
    unit : str
        Physical unit ("" when dimensionless).
    description : str
        One line for ``docs/campaigns.md`` and error messages.
    robots : tuple of str
        Robots the parameter applies to.
    lo, hi : float or None
        Physical range (inclusive) for numbers.
    choices : tuple or None
        Allowed values of a ``"choice"``.
    """

    name: str
    kind: str
    unit: str
    description: str
    robots: tuple[str, ...] = ROBOTS
    lo: float | None = None
    hi: float | None = None
    choices: tuple[Any, ...] | None = None

    def allowed(self) -> str:
        """Human-readable allowed values."""
        if self.kind == "choice":
            return "one of " + ", ".join(repr(c) for c in (self.choices or ()))
        if self.kind == "bool":
            return "true or false"
        if self.kind == "path":
            return "a path to an existing CSV file with header 'time,value'"
        unit = f" {self.unit}" if self.unit else ""
        return f"{'an integer' if self.kind == 'int' else 'a number'} in [{self.lo:g}, {self.hi:g}]{unit}"

    def check(self, value: Any, where: str = "") -> Any:
        """Return ``value`` coerced, or raise `CampaignSpecError` naming the key and the range."""
        at = f" ({where})" if where else ""
        bad = CampaignSpecError(
            f"parameter '{self.name}'{at} = {value!r} is not allowed: {self.description}; "
            f"expected {self.allowed()}"
        )
        if self.kind == "choice":
            if value not in (self.choices or ()):
                raise bad
            return value
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise bad
            return value
        if self.kind == "path":
            if not isinstance(value, str) or not Path(value).expanduser().is_file():
                raise bad
            return str(Path(value).expanduser().resolve())
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        if self.kind == "int" and not float(value).is_integer():
            raise bad
        v = int(value) if self.kind == "int" else float(value)
        if not math.isfinite(v) or (self.lo is not None and v < self.lo) or (self.hi is not None and v > self.hi):
            raise bad
        return v


_HALF_PI_GUARD = math.pi / 2 - 0.1

PARAMETERS: dict[str, Parameter] = {p.name: p for p in [
    # -- scenario --------------------------------------------------------------------------------
    Parameter("robot", "choice", "", "robot model (paper 1 2-DOF or paper 2 1-DOF)", choices=ROBOTS),
    Parameter("controller", "choice", "", "control law of controller.registry",
              choices=LAWS["2dof"] + LAWS["1dof"]),
    Parameter("duration", "float", "s", "run length", lo=0.01, hi=600.0),
    Parameter("Ts", "float", "s", "sampling period = communication step", lo=1e-4, hi=0.02),
    Parameter("seed", "int", "", "seed of the sensor noise (default: derived from the master seed "
              "and the repeat index)", lo=0, hi=2**31 - 1),
    Parameter("ss_window", "float", "s", "length of the final window used by the steady-state metrics",
              lo=0.01, hi=100.0),
    # -- trajectory ------------------------------------------------------------------------------
    Parameter("phi1_target", "float", "rad", "tip azimuth target phi1*", ("2dof",), lo=-math.pi, hi=math.pi),
    Parameter("phi2_star", "float", "rad", "tip attitude target phi2* (paper 1 Remark 1: |phi2*| < pi/2 - 0.1)",
              ("2dof",), lo=-_HALF_PI_GUARD, hi=_HALF_PI_GUARD),
    Parameter("theta_target", "float", "rad", "tip target of the 1-DOF move (aimed through the object)",
              ("1dof",), lo=-3.0, hi=3.0),
    Parameter("move_start", "float", "s", "start of the rest-to-rest move", lo=0.0, hi=100.0),
    Parameter("move_duration", "float", "s", "duration of the rest-to-rest move", lo=0.05, hi=100.0),
    # -- strain-gauge disturbance (tip-angle units, paper 1 (25)) --------------------------------
    Parameter("disturbance_gauge", "choice", "", "2-DOF gauge(s) the disturbance is applied to ('both': "
              "the same offset / ramp on sg1 and sg2, independent noise)", ("2dof",),
              choices=("sg1", "sg2", "both")),
    Parameter("ramp_gauge", "choice", "", "2-DOF gauge(s) the ramp drift is applied to, when it differs from "
              "disturbance_gauge (e.g. offset and noise on 'both', paper 1 Fig. 9's ramp on 'sg1')", ("2dof",),
              choices=("sg1", "sg2", "both")),
    Parameter("offset", "float", "rad", "sensor offset (tip-angle units)", lo=-0.5, hi=0.5),
    Parameter("offset_time", "float", "s", "time of the offset step", lo=0.0, hi=1000.0),
    Parameter("ramp_slope", "float", "rad/s", "slope of the ramp drift (ramp_end = offset + slope "
              "ramp_duration)", lo=-0.1, hi=0.1),
    Parameter("ramp_start", "float", "s", "start of the ramp drift", lo=0.0, hi=1000.0),
    Parameter("ramp_duration", "float", "s", "duration of the ramp drift", lo=0.0, hi=1000.0),
    Parameter("ramp_end", "float", "rad", "disturbance (offset + ramp) at the end of the ramp", lo=-0.5, hi=0.5),
    Parameter("noise_sigma", "float", "rad", "standard deviation of the additive Gaussian noise",
              lo=0.0, hi=0.1),
    Parameter("noise_bandwidth", "float", "Hz", "band limit of the noise (omitted: white noise)",
              lo=0.01, hi=1e4),
    Parameter("disturbance_file", "path", "", "recorded disturbance (CSV 'time,value' in rad) added "
              "to the gauge"),
    Parameter("disturbance_scale", "float", "", "factor applied to the recorded disturbance", lo=-100.0, hi=100.0),
    # -- plant -----------------------------------------------------------------------------------
    Parameter("m_t", "float", "kg", "tip payload mass of the plant (controller model unchanged)",
              lo=1e-4, hi=1.0),
    Parameter("kappa", "float", "N.m/rad", "link stiffness of the plant (controller model unchanged)",
              lo=0.01, hi=100.0),
    Parameter("friction", "float", "", "Coulomb friction of the motors as a multiple of the papers' "
              "values (0 = off, 1 = paper 1 Table I / paper 2 Table 2)", lo=0.0, hi=10.0),
    Parameter("V_s", "float", "V", "amplifier saturation (plant amplifiers and controller model)",
              lo=0.05, hi=100.0),
    # -- controller ------------------------------------------------------------------------------
    Parameter("p", "float", "1/s", "inner-loop pole p (eps = -1/p, paper 1 (7)-(8))", lo=-1000.0, hi=-1.0),
    Parameter("torque_ref", "float", "N.m", "commanded contact torque of the 1-DOF force control",
              ("1dof",), lo=0.001, hi=1.0),
    # -- environment (1-DOF) ---------------------------------------------------------------------
    Parameter("env_K", "float", "N/m", "environment stiffness K (paper 2 (11), Table 3)", ("1dof",),
              lo=0.0, hi=1e6),
    Parameter("env_v", "float", "N.s/m", "environment damping v", ("1dof",), lo=0.0, hi=1e4),
    Parameter("env_enabled", "bool", "", "environment present (false: free motion only)", ("1dof",)),
    Parameter("env_table", "choice", "", "force-dependent impedance of the object: 'none' (constant "
              "env_K, env_v) or 'table3' (paper 2 Table 3's foam, interpolated)", ("1dof",),
              choices=("none", "table3")),
    Parameter("theta_c", "float", "rad", "angle of the undeformed environment surface", ("1dof",),
              lo=-3.0, hi=3.0),
]}

DEFAULTS: dict[str, dict[str, Any]] = {
    "2dof": {"controller": "foc", "duration": 14.0, "Ts": 0.002, "phi1_target": 0.3,
             "phi2_star": math.pi / 8, "move_start": 0.5, "move_duration": 1.5, "ss_window": 1.0,
             "disturbance_gauge": "sg1", "friction": 0.0},
    "1dof": {"controller": "dalpha", "duration": 5.0, "Ts": 0.001, "theta_target": 0.8,
             "move_start": 0.2, "move_duration": 2.0, "ss_window": 0.5, "friction": 0.0},
}
"""Scenario defaults per robot. Coulomb friction is off by default (as in the papers' simulations);
``friction = 1`` switches on the tables' values (paper 1 Sec. VI-G experiments)."""


def suggest(name: str, candidates: list[str] | tuple[str, ...]) -> str:
    """``" (did you mean 'x'?)"`` for a near miss, else ``""``."""
    close = difflib.get_close_matches(name, list(candidates), n=3, cutoff=0.6)
    return f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""


def lookup(name: str, robot: str | None = None, where: str = "") -> Parameter | None:
    """The `Parameter` ``name``; None for a ``law.*`` key; `CampaignSpecError` for anything else."""
    if name.startswith(LAW_PREFIX) and len(name) > len(LAW_PREFIX):
        return None
    at = f" in {where}" if where else ""
    if name not in PARAMETERS:
        names = sorted(PARAMETERS)
        raise CampaignSpecError(
            f"unknown parameter '{name}'{at}{suggest(name, names)}; allowed: {', '.join(names)}, "
            f"or '{LAW_PREFIX}<name>' for a control-law override"
        )
    par = PARAMETERS[name]
    if robot is not None and robot not in par.robots:
        raise CampaignSpecError(
            f"parameter '{name}'{at} applies to the {'/'.join(par.robots)} robot, not '{robot}'"
        )
    return par


def check_value(name: str, value: Any, robot: str | None = None, where: str = "") -> Any:
    """Look ``name`` up and check ``value`` (``law.*`` values are checked by `make_law` later)."""
    par = lookup(name, robot, where)
    if par is None:
        numbers = isinstance(value, list) and value and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        if isinstance(value, dict) or (isinstance(value, list) and not numbers):
            raise CampaignSpecError(f"control-law override '{name}'{' in ' + where if where else ''} = "
                                    f"{value!r}: give a single number, string or boolean, or a list of numbers "
                                    "(e.g. law.realisation_band = [0.1, 3000])")
        return value
    return par.check(value, where)


def build_setup(params: dict[str, Any]) -> RunSetup:
    """Turn one run's full parameter dictionary into a `RunSetup`.

    Raises
    ------
    CampaignSpecError
        Unknown keys, values out of range, a controller for the other robot, inconsistent ramp.
    """
    robot = params.get("robot")
    if robot not in ROBOTS:
        raise CampaignSpecError(f"parameter 'robot' = {robot!r}: expected one of {', '.join(ROBOTS)}")
    p = dict(DEFAULTS[robot])
    p.update(params)
    for key, value in p.items():
        check_value(key, value, robot)
    if p["controller"] not in LAWS[robot]:
        raise CampaignSpecError(
            f"parameter 'controller' = {p['controller']!r} is not a {robot} law; {robot} laws: "
            f"{', '.join(LAWS[robot])}"
        )
    s = RunSetup(robot=robot, controller=p["controller"], duration=float(p["duration"]), Ts=float(p["Ts"]),
                 seed=int(p.get("seed", 1)), ss_window=float(p["ss_window"]))
    s.law = {k[len(LAW_PREFIX):]: v for k, v in p.items() if k.startswith(LAW_PREFIX)}
    for key, apply in _APPLY.items():
        if key in p:
            apply(p[key], s, p)
    _apply_disturbance(s, p)
    return s


# -- mappings --------------------------------------------------------------------------------------
def _plant(s: RunSetup, two: str, one: str, value: Any) -> None:
    s.starts[f"plant.{two if s.robot == '2dof' else one}"] = value


def _friction(v: float, s: RunSetup, p: dict) -> None:
    if s.robot == "2dof":
        s.starts["plant.Gamma_nlc1"] = v * COULOMB_2DOF[0]
        s.starts["plant.Gamma_nlc2"] = v * COULOMB_2DOF[1]
    else:
        s.starts["plant.Gamma_coul"] = v * COULOMB_1DOF


def _vs(v: float, s: RunSetup, p: dict) -> None:
    for amp in (("amp1", "amp2") if s.robot == "2dof" else ("amp",)):
        s.starts[f"{amp}.V_s"] = v
    s.law.setdefault("V_s", v)


#: Paper 2 Table 3: (coupling torque [N m], K [N/m], v [N s/m]) of the foam object.
TABLE3: tuple[tuple[float, float, float], ...] = (
    (0.067, 6.60, 0.16), (0.076, 7.34, 0.17), (0.101, 8.48, 0.18),
    (0.145, 9.44, 0.19), (0.161, 9.67, 0.19), (0.183, 9.91, 0.20))


def _env_table(v: str, s: RunSetup) -> None:
    if v == "table3":
        s.starts["plant.impedance_table"] = "; ".join(f"{g} {k} {d}" for g, k, d in TABLE3)
        s.starts["plant.impedance_mode"] = 0


def _traj(key: str) -> Callable[[Any, RunSetup, dict], None]:
    def apply(v: Any, s: RunSetup, p: dict) -> None:
        s.trajectory[key] = float(v)
    return apply


_APPLY: dict[str, Callable[[Any, RunSetup, dict], None]] = {
    "m_t": lambda v, s, p: _plant(s, "m_t", "m", v),
    "kappa": lambda v, s, p: _plant(s, "kappa", "c", v),
    "friction": _friction,
    "V_s": _vs,
    "p": lambda v, s, p: s.law.setdefault("p", v),
    "torque_ref": lambda v, s, p: s.law.setdefault("torque_ref", v),
    "env_K": lambda v, s, p: s.starts.__setitem__("plant.K_env", v),
    "env_v": lambda v, s, p: s.starts.__setitem__("plant.v_env", v),
    "env_enabled": lambda v, s, p: s.starts.__setitem__("plant.env_enabled", v),
    "theta_c": lambda v, s, p: s.starts.__setitem__("plant.theta_c", v),
    "env_table": lambda v, s, p: _env_table(v, s),
    "phi1_target": _traj("target1"),
    "phi2_star": _traj("target2"),
    "theta_target": _traj("target1"),
    "move_start": _traj("move_start"),
    "move_duration": _traj("move_duration"),
    "disturbance_gauge": lambda v, s, p: setattr(s, "gauge", v),
    "ramp_gauge": lambda v, s, p: setattr(s, "ramp_gauge", v),
}


def derive_seed(master: int, key: int | str) -> int:
    """A seed derived from ``master`` and ``key``: the first 31 bits of sha256(``"master:key"``), >= 1."""
    h = hashlib.sha256(f"{master}:{key}".encode()).digest()
    return int.from_bytes(h[:4], "big") % (2**31 - 2) + 1


def _apply_disturbance(s: RunSetup, p: dict[str, Any]) -> None:
    keys = ("offset", "offset_time", "ramp_slope", "ramp_start", "ramp_duration", "ramp_end", "noise_sigma",
            "noise_bandwidth", "disturbance_file", "disturbance_scale")
    if not any(k in p for k in keys):
        return
    if s.robot != "2dof":
        gauges: tuple[str, ...] = ("sg",)
    elif s.gauge == "both":
        gauges = ("sg1", "sg2")
    else:
        gauges = (s.gauge,)
    ramped = gauges
    if s.robot == "2dof" and s.ramp_gauge:
        ramped = ("sg1", "sg2") if s.ramp_gauge == "both" else (s.ramp_gauge,)
        if not set(ramped) <= set(gauges):
            raise CampaignSpecError(f"'ramp_gauge' = {s.ramp_gauge!r} is not among the disturbed gauges "
                                    f"({s.gauge!r}): set 'disturbance_gauge' to include it")
    for i, g in enumerate(gauges):
        # the first gauge uses the run's seed; a second one an independent seed derived from it
        _disturb_gauge(s, p, g, int(s.seed) if i == 0 else derive_seed(int(s.seed), g), ramp=g in ramped)


def _disturb_gauge(s: RunSetup, p: dict[str, Any], g: str, seed: int, ramp: bool = True) -> None:
    st = s.starts
    st[f"{g}.disturbance_unit"] = 1
    offset = float(p.get("offset", 0.0))
    st[f"{g}.offset"] = offset
    st[f"{g}.offset_time"] = float(p.get("offset_time", 0.0))
    if "ramp_slope" in p and "ramp_end" in p:
        raise CampaignSpecError("give either 'ramp_slope' or 'ramp_end' (ramp_end = offset + ramp_slope "
                                "ramp_duration), not both")
    if ("ramp_slope" in p or "ramp_end" in p) and ramp:
        if "ramp_duration" not in p:
            raise CampaignSpecError("'ramp_slope'/'ramp_end' need 'ramp_duration' (and 'ramp_start')")
        start = float(p.get("ramp_start", 0.0))
        dur = float(p["ramp_duration"])
        end = offset + float(p["ramp_slope"]) * dur if "ramp_slope" in p else float(p["ramp_end"])
        st[f"{g}.ramp_enabled"] = True
        st[f"{g}.ramp_start"] = start
        st[f"{g}.ramp_duration"] = dur
        st[f"{g}.ramp_end"] = end
        s.ramp = (start, start + dur)
    sigma = float(p.get("noise_sigma", 0.0))
    if sigma > 0.0:
        st[f"{g}.noise_type"] = 2 if "noise_bandwidth" in p else 1
        st[f"{g}.noise_sigma"] = sigma
        if "noise_bandwidth" in p:
            st[f"{g}.noise_cutoff"] = float(p["noise_bandwidth"])
        st[f"{g}.seed"] = seed
    if "disturbance_file" in p:
        st[f"{g}.playback_file"] = str(p["disturbance_file"])
        st[f"{g}.playback_scale"] = float(p.get("disturbance_scale", 1.0))
