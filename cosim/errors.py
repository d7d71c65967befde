"""Exceptions of the co-simulation master; all derive from `CosimError`.

``flexlink/cli.py`` prints any `CosimError` as one clean line, so every message names the thing
that is wrong and how to fix it.
"""

from __future__ import annotations

from typing import Any


class CosimError(Exception):
    """Base class of every error raised by :mod:`cosim`."""


class FmuFileError(CosimError, OSError):
    """An ``.fmu`` file is missing, not a zip archive, unsafe (zip-slip), lacks a binary for this
    platform, is not a co-simulation FMU, or its shared library cannot be loaded."""


class SystemDefinitionError(CosimError, ValueError):
    """A system (TOML file, SSP file or Python builder) is inconsistent: unknown key, unknown FMU
    variable, type or unit mismatch, an input connected twice, bad controller port mapping."""


class AlgebraicLoopError(SystemDefinitionError):
    """The direct-feedthrough graph of the system (including the controller port) has a cycle.

    Attributes
    ----------
    cycle : list of str
        The variables on the cycle, ``"instance.variable"``, in signal-flow order.
    """

    def __init__(self, message: str, cycle: list[str]) -> None:
        super().__init__(message)
        self.cycle = cycle


class StepError(CosimError, RuntimeError):
    """An FMU returned fmiError/fmiFatal (or fmiDiscard) during a run.

    Attributes
    ----------
    instance : str
        Name of the FMU instance that failed.
    function : str
        The FMI function that returned the bad status.
    status : int
        The FMI status code (2 discard, 3 error, 4 fatal).
    time : float
        Communication point at which the call was made [s].
    step : int
        Index k of the communication step (t = t0 + k * step_size).
    fmu_log : list of str
        The FMU's own log messages captured through the logger callback (most recent last).
    result : object or None
        The partial `cosim.recording.RunResult` recorded up to the failure (set by the master).
    crash : str or None
        The signal that ended an isolated run's FMU process (``"SIGSEGV"`` ...), see `cosim.isolation`.
    """

    def __init__(
        self,
        instance: str,
        function: str,
        status: int,
        time: float,
        step: int,
        fmu_log: list[str],
        result: Any = None,
        crash: str | None = None,
    ) -> None:
        label = {1: "warning", 2: "discard", 3: "error", 4: "fatal"}.get(status, str(status))
        self.crash = crash
        errors: list[str] = []
        for entry in reversed(fmu_log):  # the trailing run of error/fatal messages of this failure
            if entry.startswith(("[Error]", "[Fatal]")):
                errors.append(entry)
            elif errors:
                break
        last = " | ".join(reversed(errors)) if errors else (fmu_log[-1] if fmu_log else "(the FMU logged nothing)")
        what = f"crashed the process ({crash}) in {function}" if crash else f"returned {label} from {function}"
        super().__init__(f"FMU instance '{instance}' {what} at t = {time:.6g} s (step {step}): {last}")
        self.instance = instance
        self.function = function
        self.status = status
        self.time = time
        self.step = step
        self.fmu_log = list(fmu_log)
        self.result = result
        self.saved_to: str | None = None

    def __str__(self) -> str:
        text = super().__str__()
        if self.saved_to:
            text += f" -- results up to this point saved in {self.saved_to}"
        return text

    def __reduce__(self) -> tuple:  # crosses process boundaries (cosim.isolation) with every field
        return (type(self), (self.instance, self.function, self.status, self.time, self.step, self.fmu_log,
                             None, self.crash), self.__dict__)


class PortError(CosimError, ValueError):
    """The controller attached to a run does not match the system's controller port."""


class RunTimeout(CosimError, TimeoutError):
    """A run exceeded its wall-clock limit (``Master.run(timeout=...)``, ``flexlink run --timeout``).

    Attributes
    ----------
    timeout : float
        The limit [s].
    time, step
        The communication point reached.
    result : object or None
        The partial `cosim.recording.RunResult` (set by the master).
    """

    def __init__(self, timeout: float, time: float, step: int, where: str = "") -> None:
        self.timeout = timeout
        self.time = time
        self.step = step
        self.where = where
        self.result: Any = None
        self.saved_to: str | None = None
        super().__init__(self._text())

    def __reduce__(self) -> tuple:
        return (type(self), (self.timeout, self.time, self.step, self.where), self.__dict__)

    def _text(self) -> str:
        text = (f"the run exceeded its time limit of {self.timeout:g} s (wall clock) at t = {self.time:.6g} s "
                f"(step {self.step}){self.where}")
        if self.saved_to:
            text += f" -- results up to this point saved in {self.saved_to}"
        return text

    def __str__(self) -> str:
        return self._text()


class NonFiniteOutput(CosimError, ArithmeticError):
    """An FMU output became NaN or infinite (``nan = "error"`` in ``[system]``, the default).

    Attributes
    ----------
    instance, variable : str
        Whose output.
    value : float
    time, step
        The communication point.
    result : object or None
        The partial `cosim.recording.RunResult` (set by the master).
    """

    def __init__(self, instance: str, variable: str, value: float, time: float, step: int) -> None:
        self.instance = instance
        self.variable = variable
        self.value = value
        self.time = time
        self.step = step
        self.result: Any = None
        self.saved_to: str | None = None
        super().__init__(self._text())

    def __reduce__(self) -> tuple:
        return (type(self), (self.instance, self.variable, self.value, self.time, self.step), self.__dict__)

    def _text(self) -> str:
        text = (f"FMU instance '{self.instance}' output '{self.variable}' is {self.value} at t = {self.time:.6g} s "
                f"(step {self.step}); the run stops (set nan = \"warn\" in [system] to go on and be warned)")
        if self.saved_to:
            text += f" -- results up to this point saved in {self.saved_to}"
        return text

    def __str__(self) -> str:
        return self._text()
