"""Run a system with its FMUs hosted in a child process (``flexlink run --isolate``).

A crashing FMU (a segfault, an abort) then ends only the child: the parent turns the crash into a
`cosim.errors.StepError` naming the FMU instance, the FMI function, the time and the step, and saves
the results recorded up to the crash; an FMU stuck inside a call is killed at the wall-clock limit
(`cosim.errors.RunTimeout`) and Ctrl-C stops the child the same way.

How: the parent forks a child that builds the `cosim.master.Master` and runs it with the C step
kernel. The child puts the recording matrices and the kernel's state (communication point, rows
recorded, the op being executed: ``current_op``) in shared memory the parent created, and tells the
parent through a pipe the matrix layout and what every op of the schedule is (instance, function);
the FMU log messages follow through the same pipe as they arrive. A child that returns sends its
`RunResult` or its exception (our exceptions pickle with every field); a child that dies leaves
the parent everything it needs in the shared memory.
"""

from __future__ import annotations

import ctypes
import faulthandler
import logging
import multiprocessing
from collections import deque
import os
import signal
import threading
import time
from collections.abc import Callable
from multiprocessing import shared_memory
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import CosimError, RunTimeout, StepError
from cosim.port import ControllerPort
from cosim.recording import RunResult
from cosim.system import System

logger = logging.getLogger(__name__)

#: FMU log lines the parent keeps (for the message of a crash).
_LOG_LINES = 100


class _ForwardingLog(deque):
    """Child side: an FMU instance's log that also sends every message to the parent."""

    def __init__(self, conn: Any, instance: str, maxlen: int) -> None:
        super().__init__(maxlen=maxlen)
        self.conn = conn
        self.instance = instance

    def append(self, line: str) -> None:  # noqa: D102 (deque API)
        super().append(line)
        try:
            self.conn.send(("log", self.instance, line))
        except (OSError, ValueError):
            pass


def _child(conn: Any, system: System, port_factory: Callable[[System], ControllerPort | None] | None,
           run_kwargs: dict[str, Any], status: Any, kernel_size: int, recording: Any,
           shape: tuple[int, int, int]) -> None:
    """The child process (forked: ``status`` and ``recording`` are the parent's shared memory)."""
    from cosim.master import Master

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when the child stops
    faulthandler.disable()  # a crashing FMU is reported by the parent, not with a Python stack dump
    rows, cols, cols64 = shape

    class ChildMaster(Master):
        def _load(self) -> None:
            super()._load()
            for inst in self.instances.values():
                inst.log = _ForwardingLog(conn, inst.name, inst.log.maxlen or 100)

        def _buffers(self, n: int, columns: int, columns64: int) -> tuple[np.ndarray, np.ndarray]:
            if (n, columns, columns64) != shape:
                raise CosimError(f"isolated run: recording {n} x {columns} + {columns64} differs from the parent's "
                                 f"{shape}")
            rec = np.ndarray((rows, cols), dtype=np.float64, buffer=recording.buf)
            rec64 = np.ndarray((rows, cols64), dtype=np.int64, buffer=recording.buf, offset=rows * cols * 8)
            return rec, rec64

        def _kernel_status(self) -> Any:
            return status.buf[:kernel_size]

        def _kernel_for(self, *args: Any, **kwargs: Any) -> Any:
            kern = super()._kernel_for(*args, **kwargs)
            conn.send(("ops", kern.describe_ops() if kern is not None else []))
            return kern

    port = None
    try:
        port = port_factory(system) if port_factory is not None else None
        with ChildMaster(system, kernel=True) as master:
            result = master.run(port, **run_kwargs)
        conn.send(("result", result))
    except BaseException as exc:  # noqa: BLE001 (sent to the parent, which raises it)
        try:
            conn.send(("error", exc))
        except Exception:  # noqa: BLE001 (an exception that does not pickle)
            conn.send(("error", CosimError(f"{type(exc).__name__}: {exc}")))
    finally:
        if port is not None:
            port.close()
        conn.close()
        os._exit(0)  # the parent owns the shared memory and every other resource


def run_isolated(
    system: System,
    port_factory: Callable[[System], ControllerPort | None] | None = None,
    duration: float | None = None,
    out_dir: str | Path | None = None,
    timeout: float | None = None,
    metadata: dict[str, Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> RunResult:
    """Run ``system`` with its FMUs in a child process (see the module docstring).

    Parameters
    ----------
    system : System
    port_factory : callable, optional
        ``port_factory(system) -> ControllerPort``, called in the child (the controller runs there
        too, so it must be built there); None: no controller.
    duration, out_dir, metadata
        As for `cosim.master.Master.run`.
    timeout : float, optional
        Wall-clock limit [s]: the child is killed when it passes, even inside an FMU call.
    progress : callable, optional
        ``progress(k, n_steps)``, called from the parent while the child runs.

    Returns
    -------
    RunResult

    Raises
    ------
    StepError
        An FMU failed, or crashed the child (``status`` 4; the message names the signal).
    RunTimeout
        ``timeout`` passed.
    """
    from cosim.kernel import FlxKernel
    from cosim.recording import check_recording_fits
    from cosim.signal_bus import SignalBus

    checked = system.check()  # definition errors here, in the parent, as in process
    layout = SignalBus(checked)
    s = system.settings
    h = s.step_size
    span = (s.stop_time - s.start_time) if duration is None else float(duration)
    n_steps = int(round(span / h)) if span > 0 else 0
    rows = n_steps // int(s.record_every) + 2
    cols, cols64 = len(layout.record_columns), len(layout.exact_columns)
    check_recording_fits(rows, cols + cols64 + 1)
    size = ctypes.sizeof(FlxKernel)
    status = shared_memory.SharedMemory(create=True, size=size)
    recording = shared_memory.SharedMemory(create=True, size=max(8, rows * (cols + cols64) * 8))
    ctx = multiprocessing.get_context("fork")
    parent_conn, child_conn = ctx.Pipe(duplex=False)
    kwargs = {"duration": duration, "out_dir": out_dir, "metadata": metadata}
    child = ctx.Process(target=_child, name="flexlink-isolated-run", daemon=True,
                        args=(child_conn, system, port_factory, kwargs, status, size, recording, (rows, cols, cols64)))
    state: dict[str, Any] = {"log": [], "ops": [], "outcome": None}
    lock = threading.Lock()

    def reader() -> None:
        while True:
            try:
                msg = parent_conn.recv()
            except (EOFError, OSError):
                return
            with lock:
                if msg[0] == "log":
                    state["log"] = (state["log"] + [(msg[1], msg[2])])[-_LOG_LINES:]
                elif msg[0] == "ops":
                    state["ops"] = msg[1]
                else:
                    state["outcome"] = msg
            if msg[0] in ("result", "error"):
                return

    kernel = FlxKernel.from_buffer(status.buf)
    kernel.current_op = -1
    child.start()
    child_conn.close()
    thread = threading.Thread(target=reader, name="flexlink-isolated-reader", daemon=True)
    thread.start()
    started = time.perf_counter()
    reason = None
    try:
        try:
            while child.is_alive():
                child.join(0.05)
                if progress is not None:
                    progress(int(kernel.k), n_steps)
                if timeout is not None and time.perf_counter() - started > timeout:
                    reason = "timeout"
                    break
        except KeyboardInterrupt:
            reason = "interrupted"
        if reason is not None and child.is_alive():
            child.kill()
        child.join()
        thread.join(5.0)
        with lock:
            outcome, ops, log = state["outcome"], list(state["ops"]), list(state["log"])
        if outcome is not None and reason is None:
            if outcome[0] == "result":
                return outcome[1]
            raise outcome[1]
        k, row, op = int(kernel.k), int(kernel.row), int(kernel.current_op)
        t = s.start_time + k * h
        result = _partial(recording, rows, cols, cols64, min(row, rows), layout, s.start_time,
                          int(s.record_every) * h, metadata)
        error = _error(reason, child.exitcode, ops, op, log, t, k, timeout)
        wall = time.perf_counter() - started
        result.metadata.update(system=system.name, steps_done=k, wall_time_s=wall, us_per_step=1e6 * wall / max(k, 1),
                               real_time_factor=(k * h) / wall if wall > 0 else None)
        _attach(result, error, t, k, out_dir)
        logger.info("%s", error)
        raise error
    finally:
        del kernel
        parent_conn.close()
        for mem in (status, recording):
            mem.close()
            mem.unlink()


def _error(reason: str | None, exitcode: int | None, ops: list, op: int, log: list[str], t: float, k: int,
           timeout: float | None) -> BaseException:
    if reason == "timeout":
        return RunTimeout(float(timeout), t, k, " (the isolated FMU process was killed)")
    if reason == "interrupted":
        return KeyboardInterrupt()
    sig = -exitcode if exitcode is not None and exitcode < 0 else None
    what = signal.Signals(sig).name if sig else f"exit status {exitcode}"
    instance, function = ops[op] if 0 <= op < len(ops) else ("?", "an FMI call")
    lines = [line for inst, line in log if inst == instance] if instance else [line for _, line in log]
    return StepError(instance or "?", function, 4, t, k, lines + [f"[Fatal] the FMU process died with {what}"],
                     crash=what)


def _attach(result: RunResult, error: BaseException, t: float, k: int, out_dir: str | Path | None) -> None:
    result.metadata["isolated"] = True
    if isinstance(error, StepError):
        result.metadata["failure"] = {"kind": "crash", "signal": error.crash, "instance": error.instance,
                                      "function": error.function, "time": t, "step": k, "fmu_log": error.fmu_log}
    elif isinstance(error, RunTimeout):
        result.metadata["failure"] = {"kind": "timeout", "time": t, "step": k, "message": str(error)}
    else:
        result.metadata["interrupted"] = f"KeyboardInterrupt at t = {t:.6g} s (step {k})"
    if out_dir is not None:
        result.save(out_dir)
        if not isinstance(error, KeyboardInterrupt):
            error.saved_to = str(out_dir)  # type: ignore[attr-defined]
    if not isinstance(error, KeyboardInterrupt):
        error.result = result  # type: ignore[attr-defined]


def _partial(recording: Any, n_rows: int, cols: int, cols64: int, rows: int, layout: Any, t0: float,
             dt: float, metadata: dict[str, Any] | None) -> RunResult:
    """The rows the child recorded before it died, from the shared memory."""
    rec = np.ndarray((n_rows, cols), dtype=np.float64, buffer=recording.buf)[:rows].copy()
    rec64 = np.ndarray((n_rows, cols64), dtype=np.int64, buffer=recording.buf, offset=n_rows * cols * 8)[:rows].copy()
    exact = {layout.record_columns[c]: (rec64[:, j].view(np.uint64) if vtype == "UInt64" else rec64[:, j]).copy()
             for j, (c, _, vtype) in enumerate(layout.exact_columns)}
    times = t0 + np.arange(rows) * dt
    return RunResult(times, list(layout.record_columns), rec, dict(metadata or {}), complete=False, exact=exact,
                     column_types=dict(layout.column_types))


__all__ = ["run_isolated"]
