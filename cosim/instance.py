"""One FMU instance driven through fmpy's low-level FMI functions.

Setup (instantiate, start values, initialisation) uses fmpy's convenience wrappers; the hot path
uses the raw ctypes function pointers fmpy loaded (``FMU2Slave._functions['fmi2DoStep']`` ...)
with preallocated value-reference and value buffers, so a step costs only the C calls plus a few
element copies. Float64 outputs are read straight into the master's signal bus (a ctypes array
shared with numpy), so they are never copied.

The FMU's own log messages are captured through the logger callback (FMI 2: fmpy's variadic
logger proxy; FMI 3: ``fmi3LogMessageCallback``) into `FmuInstance.log`, so a failing step can be
reported with the FMU's message.
"""

from __future__ import annotations

import ctypes
import logging
from collections import deque
from collections.abc import Callable
from ctypes import byref, c_bool, c_double, c_int, c_int32, c_uint
from pathlib import Path
from typing import Any

from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
from fmpy.fmi3 import FMU3Slave, fmi3LogMessageCallback
from fmpy import calloc, free
from fmpy.logging import addLoggerProxy

from cosim.errors import FmuFileError
from cosim.fmu_file import FmuFile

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


class CallFailed(Exception):
    """Internal: an FMI call returned a status worse than warning (converted to StepError)."""

    def __init__(self, instance: str, function: str, status: int) -> None:
        super().__init__(f"{instance}: {function} returned {status}")
        self.instance = instance
        self.function = function
        self.status = status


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
    """

    def __init__(
        self, name: str, fmu: FmuFile, unzip_dir: Path, log_capacity: int = 100, logging_on: bool = True
    ) -> None:
        self.name = name
        self.logging_on = logging_on
        #: set when a call returned error/fatal: only fmiFreeInstance (and fmiReset after error) remain legal
        self.failed_status = 0
        self.file = fmu
        self.fmi = fmu.fmi_version
        self.log: deque[str] = deque(maxlen=log_capacity)
        md = fmu.model_description
        cls = FMU2Slave if self.fmi == 2 else FMU3Slave
        try:
            self.fmu = cls(
                guid=md.guid if self.fmi == 2 else md.instantiationToken,
                unzipDirectory=str(unzip_dir),
                modelIdentifier=fmu.model_identifier,
                instanceName=name,
            )
        except Exception as exc:  # fmpy raises bare Exception for dlopen failures
            raise FmuFileError(
                f"instance '{name}': cannot load the shared library of {fmu.path.name}: {exc} "
                "(wrong-platform binary or missing dependency?)"
            ) from exc
        self._instantiate()
        f = self.fmu._functions
        p = "fmi2" if self.fmi == 2 else "fmi3"
        self._raw: dict[str, Any] = {
            "Float64": (f[f"{p}SetReal" if self.fmi == 2 else "fmi3SetFloat64"],
                        f[f"{p}GetReal" if self.fmi == 2 else "fmi3GetFloat64"]),
            "Int32": (f[f"{p}SetInteger" if self.fmi == 2 else "fmi3SetInt32"],
                      f[f"{p}GetInteger" if self.fmi == 2 else "fmi3GetInt32"]),
            "Boolean": (f[f"{p}SetBoolean"], f[f"{p}GetBoolean"]),
        }
        self._ctype = {"Float64": c_double, "Int32": c_int if self.fmi == 2 else c_int32,
                       "Boolean": c_int if self.fmi == 2 else c_bool}
        self._names = {"Float64": ("fmi2SetReal", "fmi2GetReal") if self.fmi == 2 else
                       ("fmi3SetFloat64", "fmi3GetFloat64"),
                       "Int32": ("fmi2SetInteger", "fmi2GetInteger") if self.fmi == 2 else
                       ("fmi3SetInt32", "fmi3GetInt32"),
                       "Boolean": (f"{p}SetBoolean", f"{p}GetBoolean")}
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

    def initialize(self, starts: dict[str, Any], start_time: float, stop_time: float) -> None:
        """Apply start values and run the initialisation mode (as ``fmpy.simulate_fmu`` does)."""
        fmu = self.fmu
        try:
            if self.fmi == 2:
                fmu.setupExperiment(startTime=start_time, stopTime=stop_time)
                self.apply(starts)
                fmu.enterInitializationMode()
                fmu.exitInitializationMode()
            else:
                self.apply(starts)
                fmu.enterInitializationMode(startTime=start_time, stopTime=stop_time)
                fmu.exitInitializationMode()
        except Exception as exc:
            raise CallFailed(self.name, f"initialization ({exc})", 3) from exc
        self.initialized = True

    def apply(self, values: dict[str, Any]) -> None:
        """Set variables by name with fmpy's convenience setters (setup only, not the hot path)."""
        fmu = self.fmu
        for name, value in values.items():
            v = self.file.variables[name]
            vr = [v.vr]
            t = v.type
            if self.fmi == 2:
                if t == "Float64":
                    fmu.setReal(vr, [value])
                elif t == "Int32":
                    fmu.setInteger(vr, [value])
                elif t == "Boolean":
                    fmu.setBoolean(vr, [value])
                else:
                    fmu.setString(vr, [value])
            else:
                setter = {"Float64": fmu.setFloat64, "Float32": fmu.setFloat32, "Int32": fmu.setInt32,
                          "Int64": fmu.setInt64, "Boolean": fmu.setBoolean,
                          "String": fmu.setString}.get(t)
                if setter is None:
                    raise FmuFileError(f"instance '{self.name}': cannot set {t} variable '{name}'")
                setter(vr, [value])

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
        """Read variables by name (setup/metadata only)."""
        out: dict[str, Any] = {}
        fmu = self.fmu
        for name in names:
            v = self.file.variables[name]
            t = v.type
            try:
                if self.fmi == 2:
                    get = {"Float64": fmu.getReal, "Int32": fmu.getInteger,
                           "Boolean": fmu.getBoolean, "String": fmu.getString}[t]
                else:
                    get = {"Float64": fmu.getFloat64, "Int32": fmu.getInt32, "Int64": fmu.getInt64,
                           "Boolean": fmu.getBoolean, "String": fmu.getString}[t]
                value = get([v.vr])[0]
                out[name] = value.decode() if isinstance(value, bytes) else value
            except Exception as exc:  # noqa: BLE001
                logger.debug("cannot read %s.%s: %s", self.name, name, exc)
        return out

    # -- hot-path closures ----------------------------------------------------------------------
    def make_setter(self, vtype: str, pairs: list[tuple[str, int]], bus: ctypes.Array) -> Callable[[float], None]:
        """A closure that copies bus slots into inputs and calls fmiSet<type> once.

        Parameters
        ----------
        vtype : str
            ``Float64``, ``Int32`` or ``Boolean``.
        pairs : list of (variable name, bus slot)
        bus : ctypes array of c_double
        """
        n = len(pairs)
        vrs = (c_uint * n)(*[self.file.variables[v].vr for v, _ in pairs])
        buf = (self._ctype[vtype] * n)()
        fn = self._raw[vtype][0]
        comp = self.fmu.component
        fname = self._names[vtype][0]
        inst = self.name
        slots = [s for _, s in pairs]
        extra = () if self.fmi == 2 else (n,)  # FMI 3 also passes nValues
        conv = {"Float64": float, "Int32": lambda x: int(round(x)), "Boolean": lambda x: x != 0.0}[vtype]
        if vtype == "Float64" and n == 1:
            s0 = slots[0]

            def set1(_t: float = 0.0) -> None:
                buf[0] = bus[s0]
                st = fn(comp, vrs, 1, buf, *extra)
                if st > 1:
                    raise CallFailed(inst, fname, st)

            return set1
        idx = list(enumerate(slots))

        def setn(_t: float = 0.0) -> None:
            for i, s in idx:
                buf[i] = conv(bus[s])
            st = fn(comp, vrs, n, buf, *extra)
            if st > 1:
                raise CallFailed(inst, fname, st)

        return setn

    def make_getter(self, vtype: str, pairs: list[tuple[str, int]], bus: ctypes.Array) -> Callable[[float], None]:
        """A closure that calls fmiGet<type> once and leaves the values in their bus slots.

        Float64 variables must occupy consecutive slots: they are read in place.
        """
        n = len(pairs)
        vrs = (c_uint * n)(*[self.file.variables[v].vr for v, _ in pairs])
        fn = self._raw[vtype][1]
        comp = self.fmu.component
        fname = self._names[vtype][1]
        inst = self.name
        slots = [s for _, s in pairs]
        extra = () if self.fmi == 2 else (n,)  # FMI 3 also passes nValues
        if vtype == "Float64":
            first = slots[0]
            if slots != list(range(first, first + n)):
                raise AssertionError("Float64 outputs of one instance must use consecutive bus slots")
            view = (c_double * n).from_buffer(bus, first * ctypes.sizeof(c_double))

            def getf(_t: float = 0.0) -> None:
                st = fn(comp, vrs, n, view, *extra)
                if st > 1:
                    raise CallFailed(inst, fname, st)

            getf.keep = view  # type: ignore[attr-defined]
            return getf
        buf = (self._ctype[vtype] * n)()
        idx = list(enumerate(slots))

        def getn(_t: float = 0.0) -> None:
            st = fn(comp, vrs, n, buf, *extra)
            if st > 1:
                raise CallFailed(inst, fname, st)
            for i, s in idx:
                bus[s] = buf[i]

        return getn

    def make_stepper(self, step_size: float) -> Callable[[float], None]:
        """A closure ``do_step(t)`` that advances the FMU from t to t + step_size."""
        comp = self.fmu.component
        inst = self.name
        h = float(step_size)
        if self.fmi == 2:
            fn = self.fmu._functions["fmi2DoStep"]

            def step2(t: float) -> None:
                st = fn(comp, t, h, 1)
                if st > 1:
                    raise CallFailed(inst, "fmi2DoStep", st)

            return step2
        fn = self.fmu._functions["fmi3DoStep"]
        event = c_bool(False)
        term = c_bool(False)
        early = c_bool(False)
        last = c_double(0.0)
        pe, pt, pr, pl = byref(event), byref(term), byref(early), byref(last)

        def step3(t: float) -> None:
            st = fn(comp, t, h, True, pe, pt, pr, pl)
            if st > 1:
                raise CallFailed(inst, "fmi3DoStep", st)
            if term.value:
                raise CallFailed(inst, "fmi3DoStep (terminateSimulation requested)", 4)

        return step3

