"""The controller port: how the master exchanges measured signals and commands with a controller.

Each communication point t_k the master calls ``exchange(t_k, measured, out)`` once, with the
measured signals at t_k (``measured``, ordered as the port's ``measured`` names) and a
preallocated ``out`` (ordered as ``commands``) that the port fills; the commands are applied with
zero-order hold over [t_k, t_k + Ts). The master maps signals by name, so a port may list them in
any order. The hil issue adds process and CAN transports implementing the same three methods.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

logger = logging.getLogger(__name__)


@runtime_checkable
class ControllerPort(Protocol):
    """What the master needs from a controller (in process, another process, CAN hardware).

    Attributes
    ----------
    measured : tuple of str
        Measured-signal names, in the order of the ``measured`` array of `exchange`.
    commands : tuple of str
        Command names, in the order of ``out``.
    sample_time : float or None
        Sampling period the controller was designed for (checked against the step size), or None.
    """

    measured: tuple[str, ...]
    commands: tuple[str, ...]
    sample_time: float | None

    def reset(self) -> None:
        """Return to the initial state before a (re)run."""

    def exchange(self, t: float, measured: np.ndarray, out: np.ndarray) -> None:
        """Hand over the measured signals at ``t`` and write the commands to hold until t + Ts."""

    def close(self) -> None:
        """Release resources (processes, buses); called once when the run is over."""


class LawPort:
    """In-process adapter around a `controller.law.ControlLaw` (the law's ``step`` is called directly).

    Parameters
    ----------
    law : controller.law.ControlLaw
        Any object with ``measured``, ``commands``, ``sample_time``, ``reset()`` and
        ``step(t, measured, out)``.
    """

    def __init__(self, law: object) -> None:
        for attr in ("measured", "commands", "sample_time", "reset", "step"):
            if not hasattr(law, attr):
                from cosim.errors import PortError

                raise PortError(f"{type(law).__name__} is not a ControlLaw: it has no '{attr}'")
        self.law = law
        self.measured = tuple(law.measured)  # type: ignore[attr-defined]
        self.commands = tuple(law.commands)  # type: ignore[attr-defined]
        self.sample_time = float(law.sample_time)  # type: ignore[attr-defined]
        self.exchange = law.step  # type: ignore[attr-defined]  # no wrapper on the hot path

    def reset(self) -> None:
        """Reset the law."""
        self.law.reset()  # type: ignore[attr-defined]

    def exchange(self, t: float, measured: np.ndarray, out: np.ndarray) -> None:  # noqa: F811
        """Replaced per instance by the law's bound ``step`` (see ``__init__``)."""
        self.law.step(t, measured, out)  # type: ignore[attr-defined]

    def close(self) -> None:
        """Nothing to release."""


class OpenLoopPort:
    """Commands from a function of time; measured signals are ignored (recorded by the master).

    Parameters
    ----------
    commands : sequence of str
        Command names.
    command : callable
        ``command(t) -> sequence of float`` (one value per command).
    measured : sequence of str
        Measured-signal names the system exposes (may be empty).
    """

    def __init__(
        self,
        commands: Sequence[str],
        command: Callable[[float], Sequence[float]],
        measured: Sequence[str] = (),
    ) -> None:
        self.commands = tuple(commands)
        self.measured = tuple(measured)
        self.sample_time: float | None = None
        self._command = command

    def reset(self) -> None:
        """Stateless."""

    def exchange(self, t: float, measured: np.ndarray, out: np.ndarray) -> None:
        """Write ``command(t)`` into ``out``."""
        out[:] = self._command(t)

    def close(self) -> None:
        """Nothing to release."""


class PDPort:
    """Joint PD control for testing: ``q = -Kp (theta - theta_ref) - Kd dtheta_est``.

    The rate is estimated by a backward difference of the measured angle, filtered by a first-order
    low-pass with time constant ``tau_filter``. One (Kp, Kd) pair per command; the angle measured
    for command i is the signal named ``angles[i]``.

    Parameters
    ----------
    angles : sequence of str
        Measured angle names, one per command (e.g. ``("theta1", "theta2")``).
    commands : sequence of str
        Command names (e.g. ``("q1", "q2")``).
    measured : sequence of str
        Every measured-signal name of the system (the angles must be among them).
    kp, kd : sequence of float
        Gains [V/rad], [V s/rad].
    theta_ref : sequence of float or callable
        Reference angles [rad], or ``theta_ref(t) -> sequence``.
    sample_time : float
        Sampling period [s] (the master checks it equals its step).
    tau_filter : float
        Time constant of the rate filter [s].
    """

    def __init__(
        self,
        angles: Sequence[str],
        commands: Sequence[str],
        measured: Sequence[str],
        kp: Sequence[float],
        kd: Sequence[float],
        theta_ref: Sequence[float] | Callable[[float], Sequence[float]],
        sample_time: float,
        tau_filter: float = 0.01,
    ) -> None:
        self.measured = tuple(measured)
        self.commands = tuple(commands)
        self.sample_time = float(sample_time)
        self._idx = np.array([self.measured.index(a) for a in angles], dtype=np.intp)
        self.kp = np.asarray(kp, dtype=float)
        self.kd = np.asarray(kd, dtype=float)
        self._ref = theta_ref
        self._alpha = self.sample_time / (tau_filter + self.sample_time)
        self._prev = np.zeros(len(self._idx))
        self._rate = np.zeros(len(self._idx))
        self._first = True

    def reset(self) -> None:
        """Forget the previous sample."""
        self._prev[:] = 0.0
        self._rate[:] = 0.0
        self._first = True

    def exchange(self, t: float, measured: np.ndarray, out: np.ndarray) -> None:
        """PD law with filtered backward-difference rate."""
        theta = measured[self._idx]
        if self._first:
            self._prev[:] = theta
            self._first = False
        raw = (theta - self._prev) / self.sample_time
        self._rate += self._alpha * (raw - self._rate)
        self._prev[:] = theta
        ref = self._ref(t) if callable(self._ref) else self._ref
        out[:] = -self.kp * (theta - np.asarray(ref)) - self.kd * self._rate

    def close(self) -> None:
        """Nothing to release."""
