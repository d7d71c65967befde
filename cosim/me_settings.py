"""Settings of a model-exchange instance (solver, method, tolerances) and the outcome of an interval.

`MeSolverSettings` is what a system file's ``[fmus.<name>]`` says about a model-exchange FMU
(``solver``, ``method``, ``rtol``, ``atol``, ``step_size``), checked before any FMU is loaded;
`MeOutcome` is what `cosim.model_exchange.ModelExchangeStepper.advance` reports for one interval.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

from cosim.errors import SystemDefinitionError

_SOLVERS = ("cvode", "euler")
_METHODS = ("bdf", "adams")


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


@dataclass
class MeSolverSettings:
    """How one model-exchange instance is integrated.

    Attributes
    ----------
    solver : {"cvode", "euler"}
        CVODE (variable step, variable order) or fixed-step explicit Euler.
    method : {"bdf", "adams"}
        CVODE's linear multistep method (Newton iteration with a dense linear solver either way).
    rtol : float
        Relative tolerance of CVODE (0 < rtol < 1).
    atol : float or None
        Absolute tolerance of every state; None: ``rtol * nominal`` of each state (what
        ``fmpy.simulate_fmu`` does).
    euler_step : float or None
        Euler step [s]; must divide the communication step. None: one step per communication step.
    max_internal_steps : int
        Integrator steps (and events) allowed per communication interval; beyond it the step fails
        with an error naming the instance.
    """

    solver: str = "cvode"
    method: str = "bdf"
    rtol: float = 1e-6
    atol: float | None = None
    euler_step: float | None = None
    max_internal_steps: int = 5000

    def validate(self, instance: str, step_size: float | None = None) -> None:
        """Check every field (and, given ``step_size``, that ``euler_step`` divides it).

        Raises
        ------
        SystemDefinitionError
            e.g. ``"instance 'ball': rtol = -1 must be > 0"``.
        """

        def bad(key: str, value: Any, why: str) -> SystemDefinitionError:
            return SystemDefinitionError(f"instance '{instance}': {key} = {value!r} {why}")

        if self.solver not in _SOLVERS:
            raise bad("solver", self.solver, "must be one of 'cvode', 'euler'")
        if self.method not in _METHODS:
            raise bad("method", self.method, "must be one of 'bdf', 'adams'")
        if not _is_real(self.rtol) or not math.isfinite(self.rtol):
            raise bad("rtol", self.rtol, "must be a finite number > 0")
        if self.rtol <= 0:
            raise bad("rtol", self.rtol, "must be > 0")
        if self.rtol >= 1:
            raise bad("rtol", self.rtol, "must be < 1 (it is a relative tolerance)")
        for key in ("atol", "euler_step"):
            value = getattr(self, key)
            if value is None:
                continue
            if not _is_real(value) or not math.isfinite(value):
                raise bad(key, value, "must be a finite number > 0 (or absent)")
            if value <= 0:
                raise bad(key, value, "must be > 0")
        m = self.max_internal_steps
        if not isinstance(m, numbers.Integral) or isinstance(m, bool):
            raise bad("max_internal_steps", m, "must be an integer >= 1")
        if m < 1:
            raise bad("max_internal_steps", m, "must be >= 1")
        if step_size is not None and self.solver == "euler" and self.euler_step is not None:
            n = int(round(step_size / self.euler_step))
            if n < 1 or abs(n * self.euler_step - step_size) > 1e-9 * step_size:
                raise bad("euler_step", self.euler_step,
                          f"does not divide the communication step {step_size!r} s "
                          f"({step_size / self.euler_step:.6g} steps); choose step_size / n")
            if n > m:
                raise bad("euler_step", self.euler_step,
                          f"needs {n} steps per communication step, more than max_internal_steps = {m}")


@dataclass(slots=True)
class MeOutcome:
    """What `ModelExchangeStepper.start`, `advance` or `input_event` reached.

    Attributes
    ----------
    time : float
        Time reached [s]: t_end, or the time of termination.
    terminated : bool
        The FMU requested termination (terminateSimulation); the master must stop and terminate it.
    reason : str
        Why it terminated, e.g. ``"terminateSimulation from fmi2NewDiscreteStates at t = 8.8 s"``;
        empty otherwise.
    n_time_events, n_state_events, n_step_events, n_input_events : int
        Events handled since `ModelExchangeStepper.start`.
    """

    time: float
    terminated: bool = False
    reason: str = ""
    n_time_events: int = 0
    n_state_events: int = 0
    n_step_events: int = 0
    n_input_events: int = 0
