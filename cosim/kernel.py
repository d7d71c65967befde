"""The master's communication steps in C: `StepKernel` runs a `cosim.schedule.Schedule`.

Every hot-path closure of the Python master carries an `cosim.value_io.OpSpec` (what it calls,
with which buffers and bus slots); the kernel turns each into a C ``flx_op`` and runs whole
communication steps -- communication-point calls, the controller exchange hand-over, the recording
row, the stepping -- with one ctypes call per step when a controller is attached, and one call per
chunk of steps without one. What stays in Python is called back from C, once per step: the
model-exchange integrators and their input setters (`cosim.me_link`), the algebraic-loop solvers
(`cosim.loops`). Results are bit-identical to the Python path (`Master(kernel=False)`), a test
checks it for every built-in system, algorithm and FMI version; errors are the same exceptions
with the same messages.
"""

from __future__ import annotations

import ctypes
import logging
import math
from collections.abc import Callable
from ctypes import POINTER, Structure, c_double, c_int32, c_int64, c_void_p
from typing import Any

import numpy as np

from cosim.fmi_types import TYPES
from cosim.instance import Termination
from cosim.kernel_build import KernelUnavailable, kernel_library
from cosim.schedule import Schedule
from cosim.value_io import CallFailed, OpSpec

logger = logging.getLogger(__name__)

OP_SET, OP_GET, OP_DOSTEP, OP_CALL = 1, 2, 3, 4
DONE, EXCHANGE, CHUNK, FAILED, TERMINATED, NONFINITE = 0, 1, 2, 3, 4, 5

#: ctypes element type -> the kernel's FLX_C_* code
_CTYPE_CODES = {
    ctypes.c_double: 0, ctypes.c_float: 1, ctypes.c_int8: 2, ctypes.c_uint8: 3, ctypes.c_int16: 4,
    ctypes.c_uint16: 5, ctypes.c_int32: 6, ctypes.c_uint32: 7, ctypes.c_int64: 8, ctypes.c_uint64: 9,
    ctypes.c_bool: 11,
}

CALLBACK = ctypes.CFUNCTYPE(c_int32, c_double)


class FlxOp(Structure):
    """Mirror of ``flx_op`` (cosim/kernel/step_kernel.h)."""

    _fields_ = [
        ("kind", c_int32), ("fmi", c_int32), ("ctype", c_int32), ("wide", c_int32),
        ("fn", c_void_p), ("component", c_void_p), ("vrs", c_void_p), ("n_vr", c_int64),
        ("buf", c_void_p), ("n_values", c_int64), ("slots", c_void_p), ("step", c_double),
        ("substeps", c_int64), ("status_bool", c_void_p), ("status_real", c_void_p), ("in_place", c_int64),
    ]


class FlxKernel(Structure):
    """Mirror of ``flx_kernel`` (cosim/kernel/step_kernel.h)."""

    _fields_ = [
        ("bus", c_void_p), ("bus64", c_void_p), ("ops", c_void_p),
        ("first_before_start", c_int64), ("first_before_end", c_int64),
        ("first_after_start", c_int64), ("first_after_end", c_int64),
        ("before_start", c_int64), ("before_end", c_int64), ("after_start", c_int64), ("after_end", c_int64),
        ("step_start", c_int64), ("step_end", c_int64),
        ("has_port", c_int64), ("meas_slots", c_void_p), ("n_meas", c_int64), ("measured", c_void_p),
        ("cmd_slots", c_void_p), ("n_cmd", c_int64), ("commands", c_void_p),
        ("rec", c_void_p), ("n_cols", c_int64), ("rec_slots", c_void_p), ("rec64", c_void_p),
        ("n_cols64", c_int64), ("rec64_slots", c_void_p), ("every", c_int64), ("row", c_int64),
        ("t0", c_double), ("h", c_double), ("n_steps", c_int64), ("max_steps", c_int64),
        ("k", c_int64), ("phase", c_int64), ("t", c_double),
        ("failed_op", c_int64), ("status", c_int32), ("early_return", c_int32), ("term_op", c_int64),
        ("term_time", c_double), ("n_outputs", c_int64), ("nan_check", c_int64), ("nan_slot", c_int64),
        ("current_op", c_int64),
    ]


_LIB: list[Any] = []


def layout() -> list[int]:
    """Offsets of every field of `FlxOp` then `FlxKernel` (compared with the C library's)."""
    return [getattr(cls, name).offset for cls in (FlxOp, FlxKernel) for name, _ in cls._fields_]


def load_kernel() -> Any:
    """The loaded kernel library (built on first use, see `cosim.kernel_build`)."""
    if not _LIB:
        lib = ctypes.CDLL(str(kernel_library()))
        lib.flx_advance.argtypes = [POINTER(FlxKernel)]
        lib.flx_advance.restype = c_int32
        lib.flx_sizeof_op.restype = c_int64
        lib.flx_sizeof_kernel.restype = c_int64
        lib.flx_layout.argtypes = [POINTER(c_int64), c_int64]
        lib.flx_layout.restype = c_int64
        ours = layout()
        theirs = (c_int64 * len(ours))()
        n = lib.flx_layout(theirs, len(ours))
        if (n != len(ours) or list(theirs) != ours or lib.flx_sizeof_op() != ctypes.sizeof(FlxOp)
                or lib.flx_sizeof_kernel() != ctypes.sizeof(FlxKernel)):
            raise KernelUnavailable(
                f"the step kernel's struct layout differs from cosim/kernel.py ({n} C fields, {len(ours)} "
                "ctypes fields, or other offsets / sizes): rebuild the package"
            )
        _LIB.append(lib)
    return _LIB[0]


def _address(obj: Any) -> int | None:
    if obj is None:
        return None
    if isinstance(obj, c_void_p):
        return obj.value
    if isinstance(obj, int):
        return obj
    return ctypes.cast(obj, c_void_p).value


def _ctype_code(spec: OpSpec) -> int:
    ctype = TYPES[spec.vtype].ctype(spec.fmi)
    if spec.fmi == 2 and ctype is ctypes.c_int:
        return 10 if spec.vtype == "Boolean" else 6  # fmi2Boolean / fmi2Integer are int
    return _CTYPE_CODES[ctype]


class StepKernel:
    """One run of a schedule in C (see the module docstring).

    Parameters
    ----------
    plan : Schedule
        The call lists (their closures carry `OpSpec`; those without run as callbacks).
    bus, bus64 : numpy.ndarray
        The signal bus (and the exact 64-bit bus or None).
    termination : Termination
        The master's; callbacks report a request set there.
    t0, h, n_steps, every
        Time grid and recording decimation.
    rec, rec64 : numpy.ndarray
        Recording matrices (float64 and int64 rows).
    rec_slots, rec64_slots : numpy.ndarray
    port : tuple or None
        ``(meas_slots, measured, cmd_slots, commands)`` numpy arrays when a controller is attached.
    max_steps : int
        Steps per call without a port (progress reports, Ctrl-C).
    nan_outputs : int
        Check bus slots ``[0, nan_outputs)`` (the FMU outputs) for non-finite values at every
        communication point (0: no check).
    status : writable buffer, optional
        Memory to hold the kernel's state (e.g. shared memory that a watching parent process reads
        after a crash: `cosim.isolation`); default: private memory.
    """

    def __init__(self, plan: Schedule, bus: np.ndarray, bus64: np.ndarray | None, termination: Termination,
                 t0: float, h: float, n_steps: int, every: int, rec: np.ndarray, rec64: np.ndarray,
                 rec_slots: np.ndarray, rec64_slots: np.ndarray,
                 port: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None, max_steps: int = 0,
                 nan_outputs: int = 0, status: Any = None) -> None:
        self.lib = load_kernel()
        self.termination = termination
        self.error: BaseException | None = None
        self._keep: list[Any] = []
        self.specs: list[OpSpec | None] = []
        self.calls: list[Callable[[float], None]] = []
        phases = [plan.first_before, plan.first_after, plan.before, plan.after, plan.step_ops]
        ops: list[FlxOp] = []
        bounds: list[tuple[int, int]] = []
        for calls in phases:
            start = len(ops)
            for f in calls:
                ops.append(self._op(f))
            bounds.append((start, len(ops)))
        self.ops = (FlxOp * max(len(ops), 1))(*ops)
        K = FlxKernel() if status is None else FlxKernel.from_buffer(status)
        K.bus = bus.ctypes.data
        K.bus64 = bus64.ctypes.data if bus64 is not None else None
        K.ops = ctypes.addressof(self.ops)
        (K.first_before_start, K.first_before_end), (K.first_after_start, K.first_after_end), \
            (K.before_start, K.before_end), (K.after_start, K.after_end), (K.step_start, K.step_end) = bounds
        arrays = [rec_slots, rec64_slots]
        if port is not None:
            meas_slots, measured, cmd_slots, commands = port
            arrays += [meas_slots, cmd_slots]
            K.has_port = 1
            K.meas_slots, K.n_meas, K.measured = meas_slots.ctypes.data, len(meas_slots), measured.ctypes.data
            K.cmd_slots, K.n_cmd, K.commands = cmd_slots.ctypes.data, len(cmd_slots), commands.ctypes.data
        for a in arrays:
            assert a.dtype == np.int64 and a.flags.c_contiguous
        assert rec.flags.c_contiguous and rec64.flags.c_contiguous
        K.rec, K.n_cols, K.rec_slots = rec.ctypes.data, rec.shape[1], rec_slots.ctypes.data
        K.rec64, K.n_cols64, K.rec64_slots = rec64.ctypes.data, rec64.shape[1], rec64_slots.ctypes.data
        K.every, K.row, K.t0, K.h, K.n_steps, K.max_steps = every, 0, t0, h, n_steps, max_steps
        K.k, K.phase, K.failed_op, K.term_op = 0, 0, -1, -1
        K.n_outputs, K.nan_check, K.nan_slot, K.current_op = nan_outputs, int(nan_outputs > 0), -1, -1
        self.K = K
        self._pointer = ctypes.byref(K)
        self._keep += [bus, bus64, rec, rec64, *arrays]

    def _op(self, f: Callable[[float], None]) -> FlxOp:
        spec: OpSpec | None = getattr(f, "spec", None)
        self.specs.append(spec)
        self.calls.append(f)
        op = FlxOp()
        if spec is None:
            op.kind = OP_CALL
            cb = CALLBACK(self._callback(f))
            self._keep.append(cb)
            op.fn = ctypes.cast(cb, c_void_p).value
            return op
        op.fmi = spec.fmi
        op.fn = _address(spec.fn)
        op.component = _address(spec.comp)
        if spec.kind == "dostep":
            op.kind = OP_DOSTEP
            op.step, op.substeps = spec.step, spec.substeps
            if spec.status_functions is not None:
                op.status_bool, op.status_real = (_address(g) for g in spec.status_functions)
            return op
        op.kind = OP_SET if spec.kind == "set" else OP_GET
        op.ctype = _ctype_code(spec)
        op.wide = int(spec.wide)
        op.in_place = int(spec.in_place)
        op.vrs = ctypes.addressof(spec.vrs)
        op.n_vr = len(spec.vrs)
        op.buf = ctypes.addressof(spec.buf)
        op.n_values = spec.n_values
        slots = np.asarray(spec.slots, dtype=np.int64)
        self._keep.append(slots)
        op.slots = slots.ctypes.data
        return op

    def _callback(self, f: Callable[[float], None]) -> Callable[[float], int]:
        termination = self.termination

        def call(t: float) -> int:
            try:
                f(t)
            except BaseException as exc:  # noqa: BLE001 (re-raised by `failure`)
                self.error = exc
                return 1
            return 2 if termination.requested else 0

        return call

    # -- running ------------------------------------------------------------------------------
    def advance(self) -> int:
        """Run until the next exchange, chunk end, the end, a failure or a termination request."""
        return self.lib.flx_advance(self._pointer)

    @property
    def k(self) -> int:
        """Index of the communication point reached."""
        return int(self.K.k)

    @property
    def t(self) -> float:
        """Time of the current communication point."""
        return float(self.K.t)

    @property
    def row(self) -> int:
        """Rows recorded."""
        return int(self.K.row)

    def describe_ops(self) -> list[tuple[str, str]]:
        """(instance, function) of every op, in kernel order (what `current_op` indexes)."""
        out = []
        for spec, call in zip(self.specs, self.calls):
            if spec is not None:
                out.append((spec.instance, spec.function))
                continue
            owner = getattr(call, "__self__", call)
            inst = getattr(owner, "inst", None)
            if inst is not None:  # a model-exchange link (cosim.me_link.MeLink)
                out.append((inst.name, "model-exchange integration"))
            elif hasattr(owner, "slots") and hasattr(owner, "name"):  # an algebraic-loop solver
                out.append(("", f"solving the {owner.name}"))
            else:
                out.append((getattr(call, "instance", ""), getattr(call, "function", "a Python step")))
        return out

    def failure(self) -> BaseException:
        """The exception the Python path would have raised for the failed call."""
        if self.error is not None:
            return self.error
        spec = self.specs[self.K.failed_op]
        assert spec is not None
        function = spec.function
        if self.K.early_return:
            function = (f"fmi3DoStep (returned early at t = {self.K.term_time:.9g} s although early return "
                        "was not allowed)")
        return CallFailed(spec.instance, function, int(self.K.status))

    def record_termination(self) -> None:
        """Turn a termination the C side saw (a doStep) into the master's `Termination`."""
        if self.termination.requested:
            return  # a callback (model exchange) already said who and why
        spec = self.specs[self.K.term_op]
        assert spec is not None
        reason = ("fmi2DoStep returned fmi2Discard with fmi2Terminated = fmi2True" if spec.fmi == 2
                  else "fmi3DoStep returned terminateSimulation = fmi3True")
        time = self.K.term_time if not math.isnan(self.K.term_time) else self.t
        self.termination.request(spec.instance, spec.function, time, reason)


__all__ = ["StepKernel", "load_kernel", "KernelUnavailable", "DONE", "EXCHANGE", "CHUNK", "FAILED", "TERMINATED",
           "NONFINITE"]

