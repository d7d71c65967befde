"""The interface every real-time control law implements.

A control law sees what a real controller sees -- measured signals and time -- and nothing else, so
the same object runs against the FMU co-simulation (``cosim``), a controller process behind a
lock-step link, or real hardware over CAN (``hil``). The caller owns the buffers: ``step`` writes
into a preallocated output array and must not allocate.

Signal names are part of the contract between a law and the system it is wired to:

=============  ==============================================  ===================================
robot          measured (``ControlLaw.measured``)              commands (``ControlLaw.commands``)
=============  ==============================================  ===================================
2-DOF paper 1  ``theta1, theta2`` encoder angles [rad],        ``q1, q2`` amplifier command
               ``Gamma1, Gamma2`` strain-gauge torques [N m]   voltages [V]
1-DOF paper 2  ``theta_m`` encoder angle [rad],                ``q`` amplifier command voltage [V]
               ``Gamma_c`` strain-gauge torque [N m]
=============  ==============================================  ===================================
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

MEASURED_2DOF: tuple[str, ...] = ("theta1", "theta2", "Gamma1", "Gamma2")
COMMANDS_2DOF: tuple[str, ...] = ("q1", "q2")
MEASURED_1DOF: tuple[str, ...] = ("theta_m", "Gamma_c")
COMMANDS_1DOF: tuple[str, ...] = ("q",)


@runtime_checkable
class ControlLaw(Protocol):
    """A sampled control law.

    Attributes
    ----------
    measured : tuple of str
        Names of the measured signals, in the order of the ``measured`` array passed to `step`.
    commands : tuple of str
        Names of the commands, in the order of the ``out`` array `step` writes.
    sample_time : float
        The sampling period Ts [s] the law was designed and discretised for.
    """

    measured: tuple[str, ...]
    commands: tuple[str, ...]
    sample_time: float

    def reset(self) -> None:
        """Return to the initial state (as just constructed) so that a rerun is bit-identical."""

    def step(self, t: float, measured: np.ndarray, out: np.ndarray) -> None:
        """Compute the commands of the sample at time ``t``.

        Parameters
        ----------
        t : float
            Time of the sample [s] (k * sample_time).
        measured : numpy.ndarray
            Measured signals at ``t``, shape ``(len(self.measured),)``, float64.
        out : numpy.ndarray
            Preallocated output, shape ``(len(self.commands),)``, float64; written in place.
        """

    def signals(self) -> dict[str, float]:
        """Internal signals worth recording (e.g. ``u_hat1``, ``phi1_est``, ``stage``); may be empty."""
