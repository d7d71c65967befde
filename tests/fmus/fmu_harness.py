"""A uniform FMI 2.0 / 3.0 co-simulation driver over fmpy for the FMU tests.

:class:`Slave` hides the differences between ``FMU2Slave`` and ``FMU3Slave`` (instantiate,
setup, step, typed get/set, FMU state) and records every log message of the FMU, so tests can
check that an error names the variable. fmpy raises ``FMICallException`` for an error status.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from ctypes import byref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
from fmpy.fmi3 import FMU3Slave

from fmus.build import discover_models

__all__ = ["BUILT_MODELS", "MODEL_FMI", "FMICallException", "Slave", "Variable", "model_variables"]

#: Every buildable model (``variables.toml`` + ``model.c``): new models are covered automatically.
BUILT_MODELS: list[str] = discover_models()
#: (model, FMI version) pairs as pytest parameters.
MODEL_FMI = [pytest.param(m, v, id=f"{m}-fmi{v}") for m in BUILT_MODELS for v in (2, 3)]


@dataclass(frozen=True)
class Variable:
    """The parts of a model variable the tests need (read from the modelDescription.xml)."""

    name: str
    vr: int
    type: str  # Float64 | Int32 | Boolean | String (| the other FMI 3 types of the test models)
    causality: str
    variability: str
    start: Any = None
    min: float | None = None
    max: float | None = None


_TYPE_NAMES = {"Real": "Float64", "Float64": "Float64", "Integer": "Int32", "Int32": "Int32",
               "Boolean": "Boolean", "String": "String", "Enumeration": "Int32",
               **{t: t for t in ("Float32", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64",
                                 "Binary")}}


def model_variables(description: Any) -> list[Variable]:
    """The variables (except ``time``) of an fmpy ``ModelDescription``."""
    result = []
    for v in description.modelVariables:
        if v.causality == "independent":
            continue
        start = v.start
        type_ = _TYPE_NAMES[v.type]
        if start is not None and not getattr(v, "dimensions", None):  # arrays keep their text
            if type_ == "Float64":
                start = float(start)
            elif type_ == "Int32":
                start = int(start)
            elif type_ == "Boolean":
                start = start in (True, "true", "1", 1)
        result.append(Variable(
            name=v.name, vr=v.valueReference, type=type_, causality=v.causality,
            variability=v.variability, start=start,
            min=None if v.min is None else float(v.min), max=None if v.max is None else float(v.max)))
    return result


_FMI2_SINKS: dict[int, list[tuple[int, str, str]]] = {}


def _fmi2_log(env: Any, name: bytes, status: int, category: bytes, message: bytes) -> None:
    sink = _FMI2_SINKS.get(env or 0)
    if sink is not None:
        sink.append((int(status), (category or b"").decode(), (message or b"").decode()))


_FMI2_LOGGER = fmi2CallbackLoggerTYPE(_fmi2_log)


class FmuStateCalls:
    """get/set/free FMU state of an instance with ``raw`` (an fmpy FMU object) and ``fmi`` (2 or 3)."""

    def get_state(self) -> Any:
        return self.raw.getFMUState() if self.fmi == 3 else self.raw.getFMUstate()

    def set_state(self, state: Any) -> None:
        if self.fmi == 3:
            self.raw.setFMUState(state)
        else:
            self.raw.setFMUstate(state)

    def free_state(self, state: Any) -> None:
        if self.fmi == 3:
            self.raw.freeFMUState(state)
        else:
            self.raw.freeFMUstate(state)


@dataclass
class Slave(FmuStateCalls):
    """One instance of a co-simulation FMU (FMI 2 or 3) driven through fmpy.

    Parameters
    ----------
    fmu
        Path of the ``.fmu``.
    unzip_dir
        Already-extracted folder to reuse (extraction costs ~5 ms); extracted to a temporary
        folder (removed by :meth:`close`) when omitted.
    """

    fmu: Path
    unzip_dir: Path | None = None
    logging_on: bool = False
    messages: list[tuple[int, str, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._own_dir = self.unzip_dir is None
        if self.unzip_dir is None:
            self.unzip_dir = Path(extract(str(self.fmu), unzipdir=tempfile.mkdtemp(prefix="flx-test-")))
        self.description = read_model_description(str(self.unzip_dir))
        self.fmi = 3 if self.description.fmiVersion.startswith("3") else 2
        self.variables = model_variables(self.description)
        self.by_name = {v.name: v for v in self.variables}
        cls = FMU3Slave if self.fmi == 3 else FMU2Slave
        self.raw = cls(guid=self.description.guid, unzipDirectory=str(self.unzip_dir),
                       modelIdentifier=self.description.coSimulation.modelIdentifier,
                       instanceName="probe")
        self.instantiated = False

    # ---- logging ------------------------------------------------------------------------------

    def _log3(self, env: Any, status: int, category: bytes, message: bytes) -> None:
        self.messages.append((int(status), (category or b"").decode(), (message or b"").decode()))

    def log_text(self) -> str:
        """All messages logged so far, one per line."""
        return "\n".join(m for _, _, m in self.messages)

    # ---- lifecycle ------------------------------------------------------------------------------

    def instantiate(self) -> None:
        """Instantiate with a logger that records every message."""
        if self.fmi == 3:
            self.raw.instantiate(loggingOn=self.logging_on, logMessage=self._log3)
        else:
            from fmpy.fmi2 import calloc, free
            from fmpy.logging import addLoggerProxy

            key = id(self)
            _FMI2_SINKS[key] = self.messages
            callbacks = fmi2CallbackFunctions()
            callbacks.logger = _FMI2_LOGGER
            callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            callbacks.componentEnvironment = key
            # fmpy's proxy formats the printf-style FMI 2 messages; it keeps ONE global target,
            # so every instance shares the module-level logger and is told apart by its
            # componentEnvironment (per-instance callbacks would dangle and crash).
            addLoggerProxy(byref(callbacks))
            self._callbacks = callbacks  # keep alive
            self.raw.instantiate(callbacks=callbacks, loggingOn=self.logging_on)
        self.instantiated = True

    def enter_initialization(self, start: float = 0.0, stop: float | None = None) -> None:
        """``setupExperiment`` + ``enterInitializationMode`` (FMI 2) or the FMI 3 equivalent."""
        if self.fmi == 3:
            self.raw.enterInitializationMode(startTime=start, stopTime=stop)
        else:
            self.raw.setupExperiment(startTime=start, stopTime=stop)
            self.raw.enterInitializationMode()

    def exit_initialization(self) -> None:
        self.raw.exitInitializationMode()

    def initialize(self, start: float = 0.0, parameters: dict[str, Any] | None = None) -> None:
        """Instantiate (if needed), set ``parameters``, enter and exit initialization."""
        if not self.instantiated:
            self.instantiate()
        self.enter_initialization(start)
        for name, value in (parameters or {}).items():
            self.set(name, value)
        self.exit_initialization()

    def step(self, t: float, h: float) -> None:
        self.raw.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def reset(self) -> None:
        self.raw.reset()

    def terminate(self) -> None:
        self.raw.terminate()

    def free(self) -> None:
        if self.instantiated:
            self.raw.freeInstance()
            self.instantiated = False

    def close(self) -> None:
        """Free the instance, remove the extracted folder if ours.

        fmpy's ``freeInstance`` already unloads the shared library; unloading it a second time
        would drop the reference of another live instance of the same FMU (a segfault later), so
        the library is unloaded here only when no instance was ever freed.
        """
        instantiated = self.instantiated
        try:
            self.free()
        finally:
            _FMI2_SINKS.pop(id(self), None)
            if not instantiated:
                try:
                    self.raw.freeLibrary()
                except Exception:  # noqa: BLE001 - best effort on teardown
                    pass
            if self._own_dir and self.unzip_dir:
                shutil.rmtree(self.unzip_dir, ignore_errors=True)

    # ---- values ----------------------------------------------------------------------------------

    def _typed(self, type_: str, action: str) -> Any:
        names2 = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String"}
        suffix = type_ if self.fmi == 3 else names2[type_]
        return getattr(self.raw, f"{action}{suffix}")

    def get_vr(self, type_: str, vrs: list[int]) -> list[Any]:
        return list(self._typed(type_, "get")(vrs))

    def set_vr(self, type_: str, vrs: list[int], values: list[Any]) -> None:
        if type_ == "String":  # fmpy encodes str itself
            values = [v.decode() if isinstance(v, bytes) else v for v in values]
        self._typed(type_, "set")(vrs, values)

    def get(self, name: str) -> Any:
        v = self.by_name[name]
        value = self.get_vr(v.type, [v.vr])[0]
        return value.decode() if isinstance(value, bytes) else value

    def set(self, name: str, value: Any) -> None:
        v = self.by_name[name]
        self.set_vr(v.type, [v.vr], [value])

    def outputs(self) -> list[Variable]:
        return [v for v in self.variables if v.causality == "output"]

    def inputs(self) -> list[Variable]:
        return [v for v in self.variables if v.causality == "input"]

    def parameters(self) -> list[Variable]:
        return [v for v in self.variables if v.causality == "parameter"]

    def read_all(self) -> dict[str, Any]:
        """Every output and local, by name (one get per type)."""
        result: dict[str, Any] = {}
        for type_ in ("Float64", "Int32", "Boolean", "String"):
            vs = [v for v in self.variables if v.type == type_ and v.causality in ("output", "local")]
            if vs:
                for v, x in zip(vs, self.get_vr(type_, [v.vr for v in vs])):
                    result[v.name] = x
        return result

    # ---- FMU state --------------------------------------------------------------------------------


    def serialize(self, state: Any) -> bytes:
        return bytes(self.raw.serializeFMUState(state) if self.fmi == 3 else self.raw.serializeFMUstate(state))

    def deserialize(self, data: bytes) -> Any:
        return self.raw.deserializeFMUState(data) if self.fmi == 3 else self.raw.deSerializeFMUstate(data)


def all_finite(values: dict[str, Any]) -> bool:
    """True when no Float64 value in ``values`` is NaN or infinite."""
    return all(math.isfinite(x) for x in values.values() if isinstance(x, float))
