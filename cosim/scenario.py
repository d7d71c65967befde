"""The default scenario of ``flexlink run``: paper 1's 2-DOF robot with the Fig. 9 disturbance.

Paper 1 Sec. VI-E, Fig. 9: the azimuth strain gauge reads a disturbance d_1(t) in tip-angle units:
an offset of 0.0034 applied at 0 s, growing linearly from 4 s for 6 s up to 0.045, held to 14 s,
plus the high-frequency noise of Fig. 6. The paper gives the noise only as a plot: we use white
noise with sigma = 5e-4 rad (an assumption of this package; seed 1, reproducible).

The controller is the best available: ``controller.registry.make_law("foc")`` (paper 1's
fractional-order controller (59)) when the controller package is importable, else a joint PD port
(`cosim.port.PDPort`) so that the master works on its own.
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


def default_system(fmi: int | None = None) -> System:
    """The built-in 2-DOF system with the Fig. 9 disturbance on sg1."""
    system = builtin_system(DEFAULT_SYSTEM, fmi=fmi)
    for ref, value in FIG9_DISTURBANCE.items():
        system.set_start(ref, value)
    system.name = "flexlink2dof-fig9"
    return system


def _robot_of(system: System) -> str | None:
    measured = set(system.measured)
    if measured == {"theta1", "theta2", "Gamma1", "Gamma2"}:
        return "2dof"
    if measured == {"theta_m", "Gamma_c"}:
        return "1dof"
    return None


def make_port(system: System, name: str | None = None) -> tuple[ControllerPort | None, str]:
    """Build the controller port for ``system``.

    Parameters
    ----------
    system : System
    name : str, optional
        A control-law name of ``controller.registry`` (``foc``, ``pd65``, ``dalpha`` ...) or ``pd``
        for the built-in `PDPort` test controller; default: the system's ``[controller] law`` or
        the best available.

    Returns
    -------
    (port, description)
    """
    if not system.commands:
        return None, "none"
    name = name or getattr(system, "default_law", None)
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
                law = make_law(name, robot=robot, sample_time=system.settings.step_size)
            except Exception as exc:
                raise PortError(f"cannot build control law '{name}' for system '{system.name}': {exc}") from exc
            return LawPort(law), f"controller.registry:{name}"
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
