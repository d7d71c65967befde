"""Run processes and the supervised local pool.

A `Runner` is one child process that executes campaign tasks sent over a pipe
(`campaigns.run_one.execute_run`), keeping its FMUs loaded between runs. Its supervisor -- the
local pool (`LocalPoolExecutor`) or the Dask task function (`campaigns.executors`) -- knows which
task each runner executes and since when, so that

* a run that crashes its runner (segfault, abort in an FMU) is known exactly: it is re-run
  *isolated* (`cosim.isolation.run_isolated`, FMUs in a child of the runner) at most ``retries``
  times, which reports the FMU, the FMI function, the time and the step of the crash in the row
  (``failed``, failure ``model``); the other runs are not disturbed;
* a run past its wall-clock limit is stopped by the master between steps (``Master.run(timeout)``);
  one stuck inside an FMU call is killed with its runner after the limit plus `grace`, and both
  are recorded with status ``timeout``;
* a runner killed from outside (SIGKILL, the OOM killer) re-runs its task; lost twice (or more
  than ``retries`` times), the run is recorded failed with failure ``infrastructure``, which a
  resume runs again.

Runners die with their parent: ``PR_SET_PDEATHSIG`` (Linux; the kernel kills the runner at once)
and a watchdog thread that ends the runner within `WATCHDOG_PERIOD` seconds once its parent is gone
(the parent of a runner hung in an FMU call included: ctypes releases the GIL). Runners ignore
SIGINT (Ctrl-C stops the supervisor, which kills them) and run with ``faulthandler`` disabled: a
crashing FMU is reported in its row, not with a Python stack dump.
"""

from __future__ import annotations

import ctypes
import faulthandler
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from multiprocessing.connection import wait as wait_connections
from typing import Any

logger = logging.getLogger(__name__)

RowCallback = Callable[[dict[str, Any]], None]
#: How often a runner checks that its parent is alive [s].
WATCHDOG_PERIOD = 0.5
#: Signals that mean the run crashed its process (an FMU bug), not that it was killed from outside.
CRASH_SIGNALS = {signal.SIGSEGV, signal.SIGABRT, signal.SIGBUS, signal.SIGFPE, signal.SIGILL, signal.SIGSYS,
                 signal.SIGTRAP}
_PR_SET_PDEATHSIG = 1
#: What a runner sends when it takes a task (a runner lost before that is not the task's fault).
STARTED = "started"


def grace(timeout: float) -> float:
    """Seconds past a run's ``timeout`` before its runner is killed (the master stops a run between
    steps at ``timeout``; only an FMU call that does not return needs the kill)."""
    return max(5.0, 0.5 * float(timeout))


def die_with_parent(parent_pid: int, pdeathsig: bool = True) -> None:
    """Make this process end when ``parent_pid`` (its parent) ends (see the module docstring).

    ``pdeathsig``: also ask the kernel (Linux ``PR_SET_PDEATHSIG``); only where the thread that
    forked this process lives as long as its parent process.
    """
    if pdeathsig and sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover
            pass
    if os.getppid() != parent_pid:          # the parent died before the above
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(WATCHDOG_PERIOD)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="flexlink-parent-watchdog", daemon=True).start()


def _runner_main(conn: Any, parent_pid: int, level: int | None, pdeathsig: bool) -> None:
    """Body of a runner process: tasks in, rows out, until the pipe closes or None arrives."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    faulthandler.disable()
    die_with_parent(parent_pid, pdeathsig)
    if level is not None:
        logging.basicConfig(level=level, format="%(levelname)s %(name)s [worker %(process)d]: %(message)s",
                            force=True)
    from campaigns.executors import prepare_worker  # noqa: PLC0415
    from campaigns.run_one import close_masters, execute_run, remove_stale_sockets  # noqa: PLC0415

    remove_stale_sockets()
    prepare_worker()
    try:
        while True:
            try:
                task = conn.recv()
            except (EOFError, OSError):
                break
            if task is None:
                break
            conn.send(STARTED)          # from now on a death of this process is the task's
            conn.send(execute_run(task))
    finally:
        close_masters()


def _fresh_multiprocessing_state() -> None:
    """In a runner forked with ``os.fork``: be a main process to multiprocessing (as its own
    children are), so that an isolated run (`cosim.isolation`) may start its child even when the
    runner's parent is a daemonic process (a Dask worker)."""
    import multiprocessing.process as mpp  # noqa: PLC0415

    current = mpp.current_process()
    current._config = dict(current._config, daemon=False)   # noqa: SLF001 (this process's copy only)
    mpp._children = set()        # noqa: SLF001 (the parent's children are not ours: as multiprocessing's _bootstrap)


class Runner:
    """A run process (see the module docstring).

    Parameters
    ----------
    ctx : multiprocessing context, optional
        None or a ``fork`` context: ``os.fork`` (the runner starts at once with the parent's
        imports, also from a daemonic process such as a Dask worker); a ``spawn`` context elsewhere.
    level : int, optional
        Logging level to set up in the runner (None: keep what the runner inherits).
    pdeathsig : bool
        See `die_with_parent`.
    """

    def __init__(self, ctx: Any = None, level: int | None = None, pdeathsig: bool = True) -> None:
        self.conn, child = multiprocessing.Pipe(duplex=True)
        self._exitcode: int | None = None
        self.process: Any = None
        if ctx is None or ctx.get_start_method() == "fork":
            parent = os.getpid()
            pid = os.fork()
            if pid == 0:                        # the runner
                code = 0
                try:
                    self.conn.close()
                    _fresh_multiprocessing_state()
                    _runner_main(child, parent, level, pdeathsig)
                except BaseException:  # noqa: BLE001
                    logger.exception("campaign run process %d failed", os.getpid())
                    code = 1
                finally:
                    os._exit(code)
            self._pid = pid
        else:
            self.process = ctx.Process(target=_runner_main, args=(child, os.getpid(), level, pdeathsig),
                                       name="flexlink-campaign-runner", daemon=False)
            self.process.start()
            self._pid = int(self.process.pid)
        child.close()
        self.task: dict[str, Any] | None = None
        self.started = 0.0
        self.deadline = float("inf")
        self.acknowledged = False

    @property
    def pid(self) -> int:
        """Process id."""
        return self._pid

    def is_alive(self) -> bool:
        """Whether the runner process is still running."""
        return self._poll(block=False) is None

    def _poll(self, block: bool) -> int | None:
        if self._exitcode is not None:
            return self._exitcode
        if self.process is not None:
            if block:
                self.process.join()
            self._exitcode = self.process.exitcode
            return self._exitcode
        try:
            pid, status = os.waitpid(self._pid, 0 if block else os.WNOHANG)
        except ChildProcessError:
            self._exitcode = -int(signal.SIGKILL)
            return self._exitcode
        if pid == 0:
            return None
        self._exitcode = os.waitstatus_to_exitcode(status)
        return self._exitcode

    def _join(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while self._poll(block=False) is None and time.monotonic() < deadline:
            time.sleep(0.01)

    def send(self, task: dict[str, Any], attempt: int) -> None:
        """Start ``task`` (attempt ``attempt``)."""
        self.task = dict(task, attempt=attempt)
        self.acknowledged = False
        self.started = time.monotonic()
        timeout = task.get("options", {}).get("timeout")
        self.deadline = self.started + (float(timeout) + grace(timeout) if timeout else float("inf"))
        self.conn.send(task)

    def receive(self) -> dict[str, Any] | str | None:
        """The next message: `STARTED`, the finished row, or None when the runner died
        (`exit_description` says how; `acknowledged` whether it had taken its task)."""
        try:
            msg = self.conn.recv()
        except (EOFError, OSError):
            self._join(5.0)
            return None
        if msg == STARTED:
            self.acknowledged = True
        return msg

    def exit_description(self) -> tuple[str, bool]:
        """``(how the runner ended, whether that was a crash)`` after `receive` returned None."""
        code = self._poll(block=False)
        if code is not None and code < 0:
            sig = signal.Signals(-code)
            return sig.name, sig in CRASH_SIGNALS
        return f"exit status {code}", False

    def kill(self) -> None:
        """Kill the runner (SIGKILL) and reap it."""
        if self._poll(block=False) is None:
            try:
                os.kill(self._pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self._poll(block=True)
        self.conn.close()

    def stop(self) -> None:
        """Ask the runner to finish, kill it if it does not within a few seconds."""
        try:
            self.conn.send(None)
        except (OSError, ValueError):
            pass
        self._join(5.0)
        self.kill()


def mp_context() -> Any:
    """``fork`` on Linux (macOS system libraries are not fork-safe), ``spawn`` elsewhere."""
    return multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")


def failed_row(task: dict[str, Any], status: str, failure: str, error: str, attempts: int,
               executor: str) -> dict[str, Any]:
    """The row of a run that produced none itself (crash, kill, timeout, a lost worker)."""
    row = {"run_id": task["run_id"], "index": task["index"], "repeat": task["repeat"]}
    row.update({f"p.{k}": v for k, v in task["params"].items()})
    row.update(status=status, failure=failure, error=error, attempts=attempts, executor=executor, series_bytes=0)
    return row


def timeout_row(task: dict[str, Any], attempts: int, executor: str, waited: float) -> dict[str, Any]:
    """The row of a run whose runner was killed at its time limit."""
    limit = task.get("options", {}).get("timeout")
    return failed_row(task, "timeout", "timeout",
                      f"the run exceeded its time limit of {limit:g} s and did not stop between steps (an FMU "
                      f"call did not return): its process was killed after {waited:.1f} s", attempts, executor)


def after_death(task: dict[str, Any], attempt: int, how: str, crash: bool, retries: int,
                executor: str) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """What to do when a task's runner died: ``(row, None)`` to record, or ``(None, task)`` to re-run
    (a crash: isolated, to learn which FMU, at most ``retries`` times; a kill from outside: as
    before, at most ``max(1, retries)`` times -- a run is an infrastructure failure once its
    process was lost twice)."""
    if attempt <= (retries if crash else max(1, retries)):
        logger.warning("run %s: its process died (%s) on attempt %d; re-running it%s", task["run_id"], how, attempt,
                       " isolated" if crash else "")
        again = dict(task, options=dict(task.get("options", {}), isolated=True)) if crash else task
        return None, again
    if crash:
        return failed_row(task, "failed", "model", f"the run crashed its worker process ({how}) on each of "
                          f"{attempt} attempts", attempt, executor), None
    return failed_row(task, "failed", "infrastructure", f"worker process lost ({how}) on each of {attempt} attempts; "
                      "a resume runs it again", attempt, executor), None


class LocalPoolExecutor:
    """Supervised local run processes, one task in flight per process (see the module docstring).

    Parameters
    ----------
    workers : int, optional
        Run processes (default: all cores).
    retries : int
        Re-runs of a task whose process crashed or was lost before it is recorded as failed.
    start_method : str, optional
        ``"fork"`` (default on Linux) or ``"spawn"``.
    """

    name = "local"

    def __init__(self, workers: int | None = None, retries: int = 1, start_method: str | None = None) -> None:
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self.retries = int(retries)
        self._ctx = multiprocessing.get_context(start_method) if start_method else mp_context()

    def _runner(self) -> Runner:
        return Runner(self._ctx, logging.getLogger().getEffectiveLevel(), pdeathsig=True)

    def run(self, tasks: Iterable[dict[str, Any]], on_row: RowCallback) -> None:
        """Run every task; ``on_row`` gets each finished row (in completion order)."""
        source: Iterator[dict[str, Any]] = iter(tasks)
        again: deque[tuple[dict[str, Any], int]] = deque()
        idle: list[Runner] = []
        busy: dict[Any, Runner] = {}
        exhausted = False
        def fill() -> None:
            nonlocal exhausted
            while len(busy) < self.workers:
                if again:
                    task, attempt = again.popleft()
                elif not exhausted:
                    task = next(source, None)
                    if task is None:
                        exhausted = True
                        continue
                    attempt = 1
                else:
                    return
                runner = idle.pop() if idle else self._runner()
                try:
                    runner.send(task, attempt)
                except OSError:                 # died while idle: not the task's fault
                    runner.kill()
                    again.appendleft((task, attempt))
                    continue
                busy[runner.conn] = runner

        try:
            while True:
                fill()
                if not busy:
                    break
                now = time.monotonic()
                first = min(r.deadline for r in busy.values())
                ready = wait_connections(list(busy), timeout=max(0.0, min(first - now, 3600.0)))
                finished: list[tuple[dict[str, Any], int]] = []
                for conn in ready:
                    runner = busy[conn]
                    row = runner.receive()
                    if row == STARTED:
                        continue
                    del busy[conn]
                    task = runner.task or {}
                    attempt = int(task.pop("attempt", 1))
                    if row is not None:
                        idle.append(runner)
                        finished.append((row, attempt))
                        continue
                    how, crash = runner.exit_description()
                    runner.kill()
                    if not runner.acknowledged:       # lost before it took the task: not the task's fault
                        logger.warning("a run process died (%s) before taking run %s; starting another",
                                       how, task.get("run_id"))
                        again.appendleft((task, attempt))
                        continue
                    rec, retry = after_death(task, attempt, how, crash, self.retries, self.name)
                    if retry is not None:
                        again.append((retry, attempt + 1))
                    else:
                        on_row(rec)
                fill()                    # the next runs start before this process stores the finished ones
                for row, attempt in finished:
                    self._deliver(row, attempt, on_row)
                now = time.monotonic()
                for conn, runner in list(busy.items()):
                    if now >= runner.deadline:
                        del busy[conn]
                        task = runner.task or {}
                        attempt = int(task.pop("attempt", 1))
                        runner.kill()
                        logger.error("run %s: killed at its time limit", task.get("run_id"))
                        on_row(timeout_row(task, attempt, self.name, now - runner.started))
        finally:
            for runner in list(busy.values()):
                runner.kill()
            for runner in idle:
                runner.stop()

    def _deliver(self, row: dict[str, Any], attempt: int, on_row: RowCallback) -> None:
        row["attempts"] = attempt
        row["executor"] = self.name
        on_row(row)
