"""The default scenario of ``flexlink run``: paper 1's 2-DOF robot with the Fig. 9 disturbance.

Paper 1 Sec. VI-E, Fig. 9: the azimuth strain gauge reads a disturbance d_1(t) in tip-angle units:
an offset of 0.0034 applied at 0 s, growing linearly from 4 s for 6 s up to 0.045, held to 14 s,
plus the high-frequency noise of Fig. 6. The paper gives the noise only as a plot: we use white
noise with sigma = 5e-4 rad (an assumption of this package; seed 1, reproducible).

The controller is paper 1's fractional-order controller (56), realised as (67)
(``controller.registry.make_law("foc")``), when the controller package is importable, else a joint PD
port (`cosim.port.PDPort`) so that the master works on its own. Issue 13's rule for the dead-zone
remedy of the friction limit cycle: the main job uses it when it improves both figures
``flexlink run``'s summary reports (`cosim.cli.summarize`), the tip error over the ramp and the
residual vibration, on both axes. On this scenario it does not (with the discretisation of
`controller.fractional.warp_correction` its azimuth tip error over the ramp is marginally larger
than plain FOC's, although its residual vibration is several times smaller), so the default is plain
``foc``; ``flexlink run --controller foc-dz --param dead_zone_noise=[5e-4,0]`` runs the remedy
designed for these sensors (`remedy_params`). A test runs both and checks that `DEFAULT_LAW` is
what the rule picks.
"""

from __future__ import annotations

import logging
from typing import Any

from cosim.builtin import builtin_system
from cosim.errors import CosimError, PortError
from cosim.port import ControllerPort, LawPort, PDPort
from cosim.system import System

logger = logging.getLogger(__name__)

#: Start values that apply paper 1 Fig. 9 to the azimuth strain gauge ``sg1``.
FIG9_DISTURBANCE: dict[str, Any] = {
    "sg1.disturbance_unit": 1,      # tip angle [rad] (d of paper 1 eq. (25))
    "sg1.offset": 0.0034,
    "sg1.offset_time": 0.0,
    "sg1.ramp_enabled": True,
    "sg1.ramp_start": 4.0,
    "sg1.ramp_duration": 6.0,
    "sg1.ramp_end": 0.045,
    "sg1.noise_type": 1,            # white
    "sg1.noise_sigma": 5e-4,        # assumption: the paper shows the noise only as a plot
    "sg1.seed": 1,
}

DEFAULT_SYSTEM = "flexlink2dof"
DEFAULT_DURATION = 14.0


#: Control law of the default scenario (see the module docstring: issue 13's rule picks it).
DEFAULT_LAW = "foc"
#: The remedied law the rule compares with `DEFAULT_LAW`.
REMEDY_LAW = "foc-dz"


def remedy_params() -> dict[str, Any]:
    """The remedy's design input on this scenario: the white-noise sigma of each strain gauge [rad]."""
    sigma = [float(FIG9_DISTURBANCE.get(f"{gauge}.noise_sigma", 0.0))
             if FIG9_DISTURBANCE.get(f"{gauge}.noise_type", 0) else 0.0 for gauge in ("sg1", "sg2")]
    return {"dead_zone_noise": sigma}


def default_system(fmi: int | None = None) -> System:
    """The built-in 2-DOF system with the Fig. 9 disturbance on sg1 and `DEFAULT_LAW`."""
    system = builtin_system(DEFAULT_SYSTEM, fmi=fmi)
    for ref, value in FIG9_DISTURBANCE.items():
        system.set_start(ref, value)
    system.name = "flexlink2dof-fig9"
    system.default_law = DEFAULT_LAW
    system.law_params = remedy_params() if DEFAULT_LAW == REMEDY_LAW else {}
    return system


def _robot_of(system: System) -> str | None:
    measured = set(system.measured)
    if measured == {"theta1", "theta2", "Gamma1", "Gamma2"}:
        return "2dof"
    if measured == {"theta_m", "Gamma_c"}:
        return "1dof"
    return None


def law_settings(system: System, name: str | None = None, params: dict[str, Any] | None = None) -> dict[str, Any]:
    """The keyword settings of the law `make_port` builds: the system's ``[controller] params``
    when ``name`` is the system's own law (or None), overridden by ``params``."""
    own = name is None or name == system.default_law
    return {**(system.law_params if own else {}), **(params or {})}


def make_port(system: System, name: str | None = None,
              params: dict[str, Any] | None = None) -> tuple[ControllerPort | None, str]:
    """Build the controller port for ``system``.

    Parameters
    ----------
    system : System
    name : str, optional
        A control-law name of ``controller.registry`` (``foc``, ``pd65``, ``dalpha`` ...) or
        ``pd-test`` for the built-in `PDPort` test controller; default: the system's
        ``[controller] law`` or the best available.
    params : dict, optional
        Keyword settings of the law (``flexlink run --param``), over the system's
        ``[controller] params`` when the law is the system's own.

    Returns
    -------
    (port, description)
    """
    if not system.commands:
        if params:
            raise PortError(f"system '{system.name}' has no controller commands: --param {sorted(params)} has no "
                            "law to set")
        return None, "none"
    settings = law_settings(system, name, params)
    name = name or system.default_law
    robot = _robot_of(system)
    if name != "pd-test":
        try:
            from controller.registry import make_law  # noqa: PLC0415 (optional layer)
        except ImportError as exc:
            logger.warning("controller package not available (%s): using the PD test port", exc)
        else:
            if name is None:
                name = "foc" if robot == "2dof" else "dalpha"
            try:
                law = make_law(name, robot=robot, sample_time=system.settings.step_size, **settings)
            except Exception as exc:
                raise PortError(f"cannot build control law '{name}' for system '{system.name}': {exc}") from exc
            return LawPort(law), f"controller.registry:{name}"
    if params:
        raise PortError(f"the PD test port takes no settings: --param {sorted(params)} only applies to "
                        "controller.registry laws")
    return _pd_port(system, robot), "cosim.port.PDPort"


def _pd_port(system: System, robot: str | None) -> PDPort:
    ts = system.settings.step_size
    if robot == "2dof":
        return PDPort(["theta1", "theta2"], ["q1", "q2"], list(system.measured), kp=[20.0, 20.0],
                      kd=[1.0, 1.0], theta_ref=[0.3, 0.39269908169872414], sample_time=ts)
    if robot == "1dof":
        return PDPort(["theta_m"], ["q"], list(system.measured), kp=[4.0], kd=[0.2], theta_ref=[0.2],
                      sample_time=ts)
    raise CosimError(
        f"system '{system.name}' has commands {list(system.commands)} but no controller matches its "
        "measured signals; run it from Python with your own ControllerPort"
    )
