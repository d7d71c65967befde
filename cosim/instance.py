"""One FMU instance driven through fmpy's low-level FMI functions.

Setup (instantiate, configuration mode for FMI 3 structural parameters, start values of every
type and shape, initialisation) uses fmpy's convenience wrappers; the hot path uses the raw ctypes
function pointers fmpy loaded (``FMU2Slave._functions['fmi2DoStep']`` ...) through the closures
of `cosim.value_io`, so a step costs only the C calls plus a few element copies.

A co-simulation instance steps with fmiDoStep, ``substeps`` times per communication step when it
runs at its own rate (inputs held). A model-exchange instance is advanced by its own integrator
(`cosim.model_exchange`). An FMU that asks to end the simulation (FMI 2: fmi2Discard with
fmi2Terminated; FMI 3: terminateSimulation; model exchange: terminateSimulation from an event
update) records the request in the master's `Termination` instead of failing.

The FMU's own log messages are captured through the logger callback (FMI 2: fmpy's variadic
logger proxy; FMI 3: ``fmi3LogMessageCallback``) into `FmuInstance.log`, so a failing step can be
reported with the FMU's message.
"""

from __future__ import annotations

import ctypes
import logging
import math
from collections import deque
from collections.abc import Callable, Sequence
from ctypes import byref, c_bool, c_double, c_int
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmpy.fmi2 import FMU2Model, FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
from fmpy.fmi3 import FMU3Model, FMU3Slave, fmi3LogMessageCallback
from fmpy import calloc, free
from fmpy.logging import addLoggerProxy

from cosim.errors import FmuFileError
from cosim.fmi_types import TYPES
from cosim.fmu_file import CO_SIMULATION, MODEL_EXCHANGE, FmuFile
from cosim.value_io import Bus64, CallFailed, Item, OpSpec, make_getter, make_setter

logger = logging.getLogger(__name__)

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


# fmpy's variadic-logger proxy (fmpy.logging.addLoggerProxy) forwards to ONE global Python logger,
# the last one installed: all FMI 2 instances share this logger and are told apart by their
# componentEnvironment (an integer key into _FMI2_SINKS).
_FMI2_SINKS: dict[int, Callable[[int, bytes | None, bytes | None], None]] = {}
_FMI2_NEXT = [1]
_FMI2_ALLOC = fmi2CallbackAllocateMemoryTYPE(calloc)
_FMI2_FREE = fmi2CallbackFreeMemoryTYPE(free)


def _fmi2_dispatch(env, instance_name, status, category, message):  # noqa: ANN001 (C callback)
    sink = _FMI2_SINKS.get(env or 0)
    if sink is None:
        logger.debug("FMU %s [%s]: %s", (instance_name or b"").decode("utf-8", "replace"), status,
                     (message or b"").decode("utf-8", "replace"))
        return
    sink(status, category, message)


_FMI2_LOGGER = fmi2CallbackLoggerTYPE(_fmi2_dispatch)


def _fmi2_logger():
    return _FMI2_LOGGER


def _register_fmi2_sink(sink) -> int:
    key = _FMI2_NEXT[0]
    _FMI2_NEXT[0] += 1
    _FMI2_SINKS[key] = sink
    return key


#: fmi2StatusKind values (FMI 2.0 section 4.2.3)
_FMI2_LAST_SUCCESSFUL_TIME = 2
_FMI2_TERMINATED = 3


@dataclass
class Termination:
    """An FMU's request to end the simulation, shared by all steppers of a master.

    Attributes
    ----------
    requested : bool
    instance : str
        Who asked.
    function : str
        Where it was seen (``"fmi2DoStep"`` ...).
    time : float
        The time the FMU reached [s].
    reason : str
        One line for the user.
    """

    requested: bool = False
    instance: str = ""
    function: str = ""
    time: float = math.nan
    reason: str = ""

    def request(self, instance: str, function: str, time: float, reason: str) -> None:
        """Record a request (the first one wins: it is the earliest in the step order)."""
        if self.requested:
            return
        self.requested = True
        self.instance = instance
        self.function = function
        self.time = float(time)
        self.reason = reason
        logger.info("FMU instance '%s' asked to terminate at t = %.9g s: %s", instance, time, reason)

    def clear(self) -> None:
        """Forget a request (before a rerun)."""
        self.requested = False
        self.instance = self.function = self.reason = ""
        self.time = math.nan

    def as_dict(self) -> dict[str, Any]:
        """For ``run.json``."""
        return {"instance": self.instance, "function": self.function, "time": self.time, "reason": self.reason}


class FmuInstance:
    """An instantiated FMU.

    Parameters
    ----------
    name : str
        Instance name.
    fmu : FmuFile
        The checked archive.
    unzip_dir : Path
        Folder where the archive has been extracted.
    log_capacity : int
        How many of the FMU's log messages to keep.
    logging_on : bool
        ``loggingOn`` of fmiInstantiate. Some FMUs (pythonfmu) report their errors only with logging
        on; others (OpenModelica's) then log on every step, which costs time.
    interface : str
        ``"co-simulation"`` or ``"model-exchange"``.
    shapes : dict, optional
        Shapes of the FMU's array variables (after structural parameters).
    """

    def __init__(
        self,
        name: str,
        fmu: FmuFile,
        unzip_dir: Path,
        log_capacity: int = 100,
        logging_on: bool = True,
        interface: str = CO_SIMULATION,
        shapes: dict[str, tuple[int, ...]] | None = None,
    ) -> None:
        self.name = name
        self.logging_on = logging_on
        #: set when a call returned error/fatal: only fmiFreeInstance (and fmiReset after error) remain legal
        self.failed_status = 0
        self.file = fmu
        self.fmi = fmu.fmi_version
        self.interface = interface
        self.shapes = dict(shapes or {})
        self.log: deque[str] = deque(maxlen=log_capacity)
        md = fmu.model_description
        if interface == MODEL_EXCHANGE:
            cls = FMU2Model if self.fmi == 2 else FMU3Model
        else:
            cls = FMU2Slave if self.fmi == 2 else FMU3Slave
        try:
            self.fmu = cls(
                guid=md.guid if self.fmi == 2 else md.instantiationToken,
                unzipDirectory=str(unzip_dir),
                modelIdentifier=fmu.identifier(interface),
                instanceName=name,
            )
        except Exception as exc:  # fmpy raises bare Exception for dlopen failures
            raise FmuFileError(
                f"instance '{name}': cannot load the shared library of {fmu.path.name}: {exc} "
                "(wrong-platform binary or missing dependency?)"
            ) from exc
        self._instantiate()
        self.initialized = False

    # -- lifecycle ---------------------------------------------------------------------------
    def _instantiate(self) -> None:
        name = self.name
        # Some FMUs (pythonfmu) only log their errors with logging on, and lose them when the
        # categories are restricted with fmiSetDebugLogging: instantiate with logging on and leave
        # the categories alone. (Ours report errors either way and log nothing per step.)
        logging_on = self.logging_on

        def keep(status: int, category: bytes | None, message: bytes | None) -> None:
            text = (message or b"").decode("utf-8", "replace")
            cat = (category or b"").decode("utf-8", "replace")
            label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
            self.log.append(f"[{label}] {cat}: {text}" if cat else f"[{label}] {text}")
            level = logging.WARNING if status >= 1 else logging.DEBUG
            logger.log(level, "FMU %s [%s] %s: %s", name, label, cat, text)

        try:
            if self.fmi == 2:
                self._env = _register_fmi2_sink(keep)
                cb = fmi2CallbackFunctions()
                cb.logger = _fmi2_logger()
                cb.allocateMemory = _FMI2_ALLOC
                cb.freeMemory = _FMI2_FREE
                cb.componentEnvironment = self._env
                addLoggerProxy(byref(cb))
                self._callbacks = (cb,)
                self.fmu.instantiate(callbacks=cb, loggingOn=logging_on)
            else:
                def log3(env, status, category, message):  # noqa: ANN001 (C callback)
                    keep(status, category, message)

                self._callbacks = (fmi3LogMessageCallback(log3), log3)
                self.fmu.instantiate(loggingOn=logging_on, logMessage=log3)
        except Exception as exc:
            raise FmuFileError(
                f"instance '{name}': instantiating {self.file.path.name} failed: {exc}; FMU log: "
                f"{' | '.join(self.log) or '(empty)'}"
            ) from exc

    def size(self, name: str) -> int:
        """Number of values of variable ``name`` (1 for a scalar)."""
        shape = self.shapes.get(name, ())
        return math.prod(shape) if shape else 1

    def initialize(self, starts: dict[str, Any], start_time: float, stop_time: float) -> None:
        """Apply start values and run the initialisation mode (as ``fmpy.simulate_fmu`` does).

        FMI 3 structural parameters are applied first, in configuration mode. A model-exchange
        instance is left in initialisation-done state: its integrator (`cosim.model_exchange`)
        runs the initial event iteration.
        """
        fmu = self.fmu
        structural = {n: v for n, v in starts.items()
                      if self.file.variables[n].causality == "structuralParameter"}
        others = {n: v for n, v in starts.items() if n not in structural}
        try:
            if structural:
                fmu.enterConfigurationMode()
                self.apply(structural)
                fmu.exitConfigurationMode()
            if self.fmi == 2:
                fmu.setupExperiment(startTime=start_time, stopTime=stop_time)
                self.apply(others)
                fmu.enterInitializationMode()
                fmu.exitInitializationMode()
            else:
                self.apply(others)
                fmu.enterInitializationMode(startTime=start_time, stopTime=stop_time)
                fmu.exitInitializationMode()
        except CallFailed:
            raise
        except Exception as exc:
            raise CallFailed(self.name, f"initialization ({exc})", 3) from exc
        self.initialized = True

    def apply(self, values: dict[str, Any]) -> None:
        """Set variables by name with fmpy's convenience setters (setup only, not the hot path)."""
        fmu = self.fmu
        for name, value in values.items():
            v = self.file.variables[name]
            t = TYPES.get(v.type)
            access = None if t is None else (t.access2 if self.fmi == 2 else t.access3)
            if access is None or t.kind == "clock":
                raise FmuFileError(f"instance '{self.name}': cannot set {v.type} variable '{name}'")
            items = list(value) if isinstance(value, list) else [value]
            getattr(fmu, f"set{access}")([v.vr], items)

    def reset(self) -> None:
        """fmiReset: back to the instantiated state (keeps the shared library loaded)."""
        self.fmu.reset()
        self.initialized = False

    def terminate(self) -> None:
        """fmiTerminate (errors are logged, not raised: used on the way out)."""
        if not self.initialized or self.failed_status >= 3:
            return
        try:
            self.fmu.terminate()
        except Exception as exc:  # noqa: BLE001
            logger.debug("terminate of %s failed: %s", self.name, exc)
        self.initialized = False

    def free(self) -> None:
        """Free the instance and unload the library."""
        if self.fmu.component is None:
            return
        if self.failed_status >= 4:
            # fmiFatal: "the model computations are irreparably corrupted"; calling into the FMU
            # again has crashed some (pythonfmu after a Python exception in do_step): leak it.
            logger.debug("not freeing instance %s after a fatal error", self.name)
            self.fmu.component = None
            return
        try:
            self.fmu.freeInstance()
        except Exception as exc:  # noqa: BLE001
            logger.debug("freeInstance of %s failed: %s", self.name, exc)
        self.fmu.component = None
        _FMI2_SINKS.pop(getattr(self, "_env", 0), None)

    def read(self, names: list[str]) -> dict[str, Any]:
        """Read variables by name (setup/metadata only); arrays as lists, Binary as hex."""
        out: dict[str, Any] = {}
        fmu = self.fmu
        for name in names:
            v = self.file.variables[name]
            t = TYPES.get(v.type)
            access = None if t is None else (t.access2 if self.fmi == 2 else t.access3)
            if access is None or t.kind == "clock":
                continue
            try:
                get = getattr(fmu, f"get{access}")
                values = get([v.vr]) if self.fmi == 2 else get([v.vr], nValues=self.size(name))
                values = [x.decode() if isinstance(x, bytes) and t.kind == "string" else
                          (x.hex() if isinstance(x, bytes) else x) for x in values]
                out[name] = values if v.dimensions else values[0]
            except Exception as exc:  # noqa: BLE001
                logger.debug("cannot read %s.%s: %s", self.name, name, exc)
        return out

    # -- hot-path closures ----------------------------------------------------------------------
    def _raw(self, vtype: str, direction: str) -> tuple[Callable[..., int], str]:
        name = TYPES[vtype].function(self.fmi, direction)
        return self.fmu._functions[name], name

    def make_setter(
        self,
        vtype: str,
        pairs: Sequence[tuple[str, int]],
        bus: ctypes.Array,
        bus64: Bus64 | None = None,
        on_change: Callable[[Callable[[], None]], None] | None = None,
    ) -> Callable[[float], None]:
        """A closure that copies bus slots into inputs with one fmiSet<type> call.

        Parameters
        ----------
        vtype : str
            Variable type (FMI 3 name).
        pairs : sequence of (variable name, first bus slot)
            An array variable takes `size` consecutive slots.
        bus : ctypes array of c_double
        bus64 : Bus64, optional
            The exact 64-bit bus (64-bit integer types).
        on_change : callable, optional
            See `cosim.value_io.make_setter` (model exchange).
        """
        fn, fname = self._raw(vtype, "Set")
        items = self._items(pairs)
        return make_setter(fn, self.fmu.component, self.fmi, vtype, items, bus, bus64, self.name, fname,
                           on_change)

    def make_getter(
        self, vtype: str, pairs: Sequence[tuple[str, int]], bus: ctypes.Array, bus64: Bus64 | None = None
    ) -> Callable[[float], None]:
        """A closure that calls fmiGet<type> once and leaves the values in their bus slots.

        Float64 variables must occupy consecutive slots: they are read in place.
        """
        fn, fname = self._raw(vtype, "Get")
        return make_getter(fn, self.fmu.component, self.fmi, vtype, self._items(pairs), bus, bus64,
                           self.name, fname)

    def _items(self, pairs: Sequence[tuple[str, int]]) -> list[Item]:
        return [(self.file.variables[v].vr, self.size(v), s) for v, s in pairs]

    def make_stepper(self, step_size: float, termination: Termination, substeps: int = 1) -> Callable[[float], None]:
        """A closure ``do_step(t)`` that advances a co-simulation FMU from t to t + step_size.

        With ``substeps`` > 1 the FMU makes that many doSteps of ``step_size / substeps`` (inputs
        held). A termination request is recorded in ``termination`` (the closure then returns
        normally); a discard without termination, an error or a fatal status raise `CallFailed`.
        """
        comp = self.fmu.component
        inst = self.name
        h = float(step_size)
        n_sub = int(substeps)
        hs = h / n_sub
        if self.fmi == 2:
            fn = self.fmu._functions["fmi2DoStep"]
            get_bool = self.fmu._functions["fmi2GetBooleanStatus"]
            get_real = self.fmu._functions["fmi2GetRealStatus"]
            flag = c_int(0)
            last = c_double(0.0)

            def discarded(t: float, hh: float) -> bool:
                """After fmi2Discard: True (and recorded) when the FMU asks to terminate."""
                flag.value = 0
                if get_bool(comp, _FMI2_TERMINATED, byref(flag)) > 1 or not flag.value:
                    return False
                reached = t + hh
                if get_real(comp, _FMI2_LAST_SUCCESSFUL_TIME, byref(last)) <= 1:
                    reached = last.value
                termination.request(inst, "fmi2DoStep", reached,
                                    "fmi2DoStep returned fmi2Discard with fmi2Terminated = fmi2True")
                return True

            spec = OpSpec("dostep", 2, inst, "fmi2DoStep", fn, comp, step=h, substeps=n_sub,
                          status_functions=(get_bool, get_real))
            if n_sub == 1:
                def step2(t: float) -> None:
                    st = fn(comp, t, h, 1)
                    if st > 1:
                        if st == 2 and discarded(t, h):
                            return
                        raise CallFailed(inst, "fmi2DoStep", st)

                step2.spec = spec  # type: ignore[attr-defined]
                return step2

            def step2n(t: float) -> None:
                for i in range(n_sub):
                    ti = t + i * hs
                    st = fn(comp, ti, hs, 1)
                    if st > 1:
                        if st == 2 and discarded(ti, hs):
                            return
                        raise CallFailed(inst, "fmi2DoStep", st)

            step2n.spec = spec  # type: ignore[attr-defined]
            return step2n
        fn = self.fmu._functions["fmi3DoStep"]
        event = c_bool(False)
        term = c_bool(False)
        early = c_bool(False)
        last = c_double(0.0)
        pe, pt, pr, pl = byref(event), byref(term), byref(early), byref(last)

        def stopped(ti: float, hh: float) -> bool:
            if term.value:
                reached = last.value if early.value else ti + hh
                termination.request(inst, "fmi3DoStep", reached,
                                    "fmi3DoStep returned terminateSimulation = fmi3True")
                return True
            if early.value:
                raise CallFailed(inst, f"fmi3DoStep (returned early at t = {last.value:.9g} s although "
                                 "early return was not allowed)", 3)
            return False

        spec = OpSpec("dostep", 3, inst, "fmi3DoStep", fn, comp, step=h, substeps=n_sub)
        if n_sub == 1:
            def step3(t: float) -> None:
                st = fn(comp, t, h, True, pe, pt, pr, pl)
                if st > 1:
                    raise CallFailed(inst, "fmi3DoStep", st)
                if term.value or early.value:
                    stopped(t, h)

            step3.spec = spec  # type: ignore[attr-defined]
            return step3

        def step3n(t: float) -> None:
            for i in range(n_sub):
                ti = t + i * hs
                st = fn(comp, ti, hs, True, pe, pt, pr, pl)
                if st > 1:
                    raise CallFailed(inst, "fmi3DoStep", st)
                if (term.value or early.value) and stopped(ti, hs):
                    return

        step3n.spec = spec  # type: ignore[attr-defined]
        return step3n
