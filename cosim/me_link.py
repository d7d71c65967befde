"""A model-exchange instance as a component of the master.

`MeLink` joins an `cosim.instance.FmuInstance` created with the model-exchange interface and its
integrator (`cosim.model_exchange.ModelExchangeStepper`): it makes the input setters (continuous
inputs are set in Continuous-Time Mode and restart the integrator; discrete inputs are set in Event
Mode, with an event iteration, as the FMI standards require), the step closure that integrates
over one communication step, and it turns termination requests into the master's `Termination`.
Inputs are only passed to the FMU when their values changed.
"""

from __future__ import annotations

import ctypes
import logging
from collections.abc import Callable
from typing import Any

from cosim.checked_system import InstanceDrive
from cosim.instance import FmuInstance, Termination
from cosim.model_exchange import ModelExchangeStepper
from cosim.value_io import Bus64

logger = logging.getLogger(__name__)


class MeLink:
    """Drives one model-exchange instance.

    Parameters
    ----------
    inst : FmuInstance
        Instantiated with ``interface = "model-exchange"``.
    drive : InstanceDrive
        Solver settings.
    step_size : float
        The communication step [s].
    termination : Termination
        Where a termination request is recorded.
    """

    def __init__(self, inst: FmuInstance, drive: InstanceDrive, step_size: float, termination: Termination,
                 start_time: float = 0.0) -> None:
        self.inst = inst
        self.drive = drive
        self.step_size = float(step_size)
        self.start_time = float(start_time)
        self.termination = termination
        self.integrator: Any = None
        self._setters: list[Callable[[float], None]] = []

    # -- setters -------------------------------------------------------------------------------
    def make_setters(
        self, writes: dict[str, list[tuple[str, int]]], bus: ctypes.Array, bus64: Bus64 | None
    ) -> list[Callable[[float], None]]:
        """One setter per (type, continuous/discrete) group of driven inputs."""
        out: list[Callable[[float], None]] = []
        variables = self.inst.file.variables
        for vtype, pairs in writes.items():
            continuous = [p for p in pairs if variables[p[0]].variability == "continuous"]
            discrete = [p for p in pairs if variables[p[0]].variability != "continuous"]
            if continuous:
                out.append(self.inst.make_setter(vtype, continuous, bus, bus64, on_change=self._continuous))
            if discrete:
                out.append(self.inst.make_setter(vtype, discrete, bus, bus64, on_change=self._discrete))
        for setter in out:  # for messages about a crash inside (cosim.kernel.StepKernel.describe_ops)
            setter.instance = self.inst.name  # type: ignore[attr-defined]
            setter.function = "model-exchange input setting"  # type: ignore[attr-defined]
        self._setters = out
        return out

    def _continuous(self, apply: Callable[[], None]) -> None:
        apply()
        self.integrator.mark_inputs_changed()

    def _discrete(self, apply: Callable[[], None]) -> None:
        self._outcome(self.integrator.input_event(apply), "model-exchange input event")

    # -- running -------------------------------------------------------------------------------
    def start(self, t0: float) -> None:
        """After `FmuInstance.initialize`: the initial event iteration and a fresh integrator."""
        if self.integrator is not None:
            self.integrator.close()
        self.integrator = ModelExchangeStepper.from_instance(self.inst, self.drive.me)
        for setter in self._setters:
            setter.forget()  # type: ignore[attr-defined]
        self._outcome(self.integrator.start(t0), "model-exchange initial event iteration")

    def stepper(self, t: float) -> None:
        """Integrate over [t_k, t_k+1] with the inputs held (t_k+1 = t0 + (k + 1) Ts, the next
        communication point exactly as the master computes it)."""
        h = self.step_size
        t_next = self.start_time + (round((t - self.start_time) / h) + 1) * h
        self._outcome(self.integrator.advance(t, t_next), "model-exchange event update")

    def _outcome(self, outcome: Any, where: str) -> None:
        if outcome is not None and outcome.terminated:
            self.termination.request(self.inst.name, where, outcome.time, outcome.reason)

    def describe(self) -> dict[str, Any]:
        """Solver settings and statistics, for ``run.json``."""
        me = self.drive.me
        info: dict[str, Any] = {"solver": me.solver}
        if me.solver == "cvode":
            info.update(method=me.method, rtol=me.rtol, atol=me.atol)
        else:
            info["step_size"] = me.euler_step
        if self.integrator is not None:
            info.update({k: v for k, v in self.integrator.statistics().items() if k not in info})
        return info

    def close(self) -> None:
        """Free the integrator."""
        if self.integrator is not None:
            self.integrator.close()
            self.integrator = None


__all__ = ["MeLink"]
