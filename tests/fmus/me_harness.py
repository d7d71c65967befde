"""A small FMI 2.0 / 3.0 model-exchange driver over fmpy's ``FMU2Model`` / ``FMU3Model`` for the
runtime tests (the co-simulation twin is :mod:`fmu_harness`).

:class:`MEInstance` records every log message, hides the FMI 2 / 3 naming differences and
exposes the state vector, derivatives and event indicators as lists.
"""

from __future__ import annotations

import ctypes
import shutil
import tempfile
from ctypes import byref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model, fmi2CallbackFunctions
from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
from fmpy.fmi3 import FMU3Model

from fmu_harness import _FMI2_LOGGER, _FMI2_SINKS, FMICallException, FmuStateCalls

__all__ = ["FMICallException", "MEInstance"]


@dataclass
class MEInstance(FmuStateCalls):
    """One model-exchange instance of ``fmu`` (FMI 2 or 3), instantiated on creation."""

    fmu: Path
    logging_on: bool = True
    messages: list[tuple[int, str, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.unzip_dir = Path(extract(str(self.fmu), unzipdir=tempfile.mkdtemp(prefix="flx-me-")))
        self.description = read_model_description(str(self.unzip_dir))
        self.fmi = 3 if self.description.fmiVersion.startswith("3") else 2
        self.by_name = {v.name: v for v in self.description.modelVariables}
        cls = FMU3Model if self.fmi == 3 else FMU2Model
        self.raw = cls(guid=self.description.guid, unzipDirectory=str(self.unzip_dir),
                       modelIdentifier=self.description.modelExchange.modelIdentifier, instanceName="me")
        if self.fmi == 3:
            self.raw.instantiate(loggingOn=self.logging_on, logMessage=self._log3)
        else:
            from fmpy.fmi2 import calloc, free
            from fmpy.logging import addLoggerProxy

            _FMI2_SINKS[id(self)] = self.messages
            callbacks = fmi2CallbackFunctions()
            callbacks.logger = _FMI2_LOGGER
            callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            callbacks.componentEnvironment = id(self)
            addLoggerProxy(byref(callbacks))
            self._callbacks = callbacks
            self.raw.instantiate(callbacks=callbacks, loggingOn=self.logging_on)

    def _log3(self, env: Any, status: int, category: bytes, message: bytes) -> None:
        self.messages.append((int(status), (category or b"").decode(), (message or b"").decode()))

    def log_text(self) -> str:
        """All messages so far, one per line."""
        return "\n".join(m for _, _, m in self.messages)

    def close(self) -> None:
        try:
            self.raw.freeInstance()
        finally:
            _FMI2_SINKS.pop(id(self), None)
            shutil.rmtree(self.unzip_dir, ignore_errors=True)

    # ---- modes ------------------------------------------------------------------------------------

    def enter_initialization(self, start: float = 0.0, stop: float | None = None) -> None:
        if self.fmi == 3:
            self.raw.enterInitializationMode(startTime=start, stopTime=stop)
        else:
            self.raw.setupExperiment(startTime=start, stopTime=stop)
            self.raw.enterInitializationMode()

    def initialize(self, start: float = 0.0, parameters: dict[str, Any] | None = None) -> None:
        """Enter initialization, set ``parameters``, exit (the FMU is then in Event mode)."""
        self.enter_initialization(start)
        for name, value in (parameters or {}).items():
            self.set(name, value)
        self.raw.exitInitializationMode()

    def update_discrete_states(self) -> tuple[bool, bool, bool, bool, bool, float]:
        """(new discrete states needed, terminate, nominals changed, values changed, next event
        time defined, next event time)."""
        result = self.raw.updateDiscreteStates() if self.fmi == 3 else self.raw.newDiscreteStates()
        return tuple(result)  # type: ignore[return-value]

    def event_iteration(self) -> tuple[bool, bool, bool, bool, bool, float]:
        """Update discrete states until no further iteration is needed."""
        while True:
            info = self.update_discrete_states()
            if not info[0] or info[1]:
                return info

    # ---- values -----------------------------------------------------------------------------------

    def vr(self, name: str) -> int:
        return self.by_name[name].valueReference

    def _accessor(self, name: str) -> tuple[str, int, int]:
        """(fmpy type suffix, value reference, number of values at the start dimensions)."""
        v = self.by_name[name]
        suffix = {"Enumeration": "Int64" if self.fmi == 3 else "Integer"}.get(v.type, v.type)
        n = 1
        for d in v.dimensions:
            n *= d.start if d.start is not None else int(d.variable.start)
        return suffix, v.valueReference, n

    def get(self, name: str, n: int | None = None) -> Any:
        """The value of ``name`` (a list for arrays of ``n`` elements, default: start size)."""
        suffix, vr, size = self._accessor(name)
        values = getattr(self.raw, f"get{suffix}")([vr], *([n or size] if self.fmi == 3 else []))
        return values if self.by_name[name].dimensions else values[0]

    def set(self, name: str, value: Any) -> None:
        suffix, vr, _ = self._accessor(name)
        getattr(self.raw, f"set{suffix}")([vr], list(value) if isinstance(value, (list, tuple)) else [value])

    @property
    def nx(self) -> int:
        return self.raw.getNumberOfContinuousStates() if self.fmi == 3 else self.description.numberOfContinuousStates

    @property
    def nz(self) -> int:
        return self.raw.getNumberOfEventIndicators() if self.fmi == 3 else self.description.numberOfEventIndicators

    def _vector(self, method: str, n: int | None = None) -> list[float]:
        n = self.nx if n is None else n
        buffer = (ctypes.c_double * max(n, 1))()
        getattr(self.raw, method)(buffer, n)
        return list(buffer)[:n]

    def states(self) -> list[float]:
        return self._vector("getContinuousStates")

    def derivatives(self) -> list[float]:
        return self._vector("getContinuousStateDerivatives" if self.fmi == 3 else "getDerivatives")

    def indicators(self) -> list[float]:
        return self._vector("getEventIndicators", self.nz)

    def nominals(self) -> list[float]:
        return self._vector("getNominalsOfContinuousStates")

    def set_states(self, x: list[float], n: int | None = None) -> None:
        """Set the state vector ``x`` (passing ``n`` as its size, default ``len(x)``)."""
        n = len(x) if n is None else n
        buffer = (ctypes.c_double * max(len(x), n, 1))(*x)  # never read past the buffer
        self.raw.setContinuousStates(buffer, n)
