"""Executors: run campaign tasks on supervised local run processes or on a Dask cluster.

Both execute `campaigns.run_one.execute_run` in `campaigns.pool.Runner` processes that keep their
FMUs loaded between runs, and report each finished row through ``on_row(row)``; both stop a run at
its time limit, re-run a crashed run isolated to name the FMU that crashed, and re-run a run whose
process was lost (`campaigns.pool`).

Local (`campaigns.pool.LocalPoolExecutor`)
    ``workers`` run processes supervised by the campaign process.

Dask (`DaskExecutor`)
    ``distributed.Client(URL)``, one task per run, at most one in flight per worker thread. Each
    Dask worker thread executes its runs in a run process of its own (forked from the worker), so
    that a crashing or hanging FMU never takes the Dask worker down. A Dask worker that dies itself
    (killed, out of memory) ends its task as ``KilledWorker``: resubmitted at most ``retries``
    times (at least once), then recorded failed with failure ``infrastructure``. A lost scheduler: the in-flight
    runs are not recorded (nothing is charged to them); the executor waits up to ``reconnect``
    seconds for the scheduler (and a worker) to come back at the same address and goes on, or stops
    with one line (`CampaignError`) -- the store is resumable.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import os
import re
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from campaigns.errors import CampaignError
from campaigns.pool import STARTED, LocalPoolExecutor, Runner, after_death, failed_row, mp_context, timeout_row

logger = logging.getLogger(__name__)

RowCallback = Callable[[dict[str, Any]], None]
#: Dask comm schemes a scheduler address may use.
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx", "inproc")
_ADDRESS = re.compile(r"^(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.\-]+):(?P<port>\d{1,5})/?$")

__all__ = ["DaskExecutor", "InlineExecutor", "LocalPoolExecutor", "check_scheduler_address", "prepare_worker",
           "worker_state"]


def prepare_worker() -> None:
    """Worker start-up: one BLAS thread and the run's imports (`campaigns.run_one.preload`).

    Called in every run process when it starts, by `DaskExecutor` on every worker of the cluster
    when a campaign starts, and by ``dask worker --preload campaigns.dask_preload``.
    """
    from campaigns.run_one import preload  # noqa: PLC0415

    _one_blas_thread_per_worker()
    preload()


_BLAS_LIMITED: list[bool] = [False]


def _one_blas_thread_per_worker() -> None:
    """Limit BLAS/OpenMP to one thread in this worker process (once per process).

    Runs are parallel across workers already; numpy's OpenBLAS pool would add a thread per core in
    every worker, whose spin-waiting steals the other workers' cores (measured with
    ``bench/campaign.py``: 2 local workers 1.3-1.6x faster than 1 without the limit, 2.0x with it).
    """
    if _BLAS_LIMITED[0]:
        return
    _BLAS_LIMITED[0] = True
    try:
        from threadpoolctl import threadpool_limits  # noqa: PLC0415
    except ImportError:  # pragma: no cover - a declared dependency
        logger.warning("threadpoolctl is missing: BLAS threads are not limited in campaign workers")
        return
    threadpool_limits(limits=1)


def worker_state() -> dict[str, Any]:
    """What `prepare_worker` set up in this process: ``preloaded`` (the run's imports are loaded)
    and ``blas_threads`` (largest BLAS/OpenMP pool size). ``client.run(worker_state)`` checks a
    Dask cluster started with ``--preload campaigns.dask_preload``."""
    from threadpoolctl import threadpool_info  # noqa: PLC0415

    return {"preloaded": "controller.registry" in sys.modules,
            "blas_threads": max((int(p.get("num_threads", 1)) for p in threadpool_info()), default=1)}


def check_scheduler_address(address: str) -> str:
    """``address`` if it looks like a Dask scheduler address (``tcp://HOST:PORT``), else a one-line
    `CampaignError` saying what one looks like."""
    m = _ADDRESS.match(address.strip())
    if not m or (m.group("scheme") or "tcp") not in SCHEDULER_SCHEMES or not 0 < int(m.group("port")) < 65536:
        raise CampaignError(f"--scheduler {address!r} is not a Dask scheduler address; use tcp://HOST:PORT "
                            "(e.g. tcp://127.0.0.1:8786, started with 'dask scheduler --host 127.0.0.1 --port 8786')")
    return address.strip()


class InlineExecutor:
    """Run the tasks one after the other in the calling process (``--workers 0``).

    No crash isolation (a segfaulting FMU takes the campaign down; rerunning resumes it) and no
    kill of a hung FMU (the time limit is checked between steps only); useful for debugging,
    profiling and short campaigns where starting processes dominates.
    """

    name = "inline"

    def run(self, tasks: Iterable[dict[str, Any]], on_row: RowCallback) -> None:
        """Run every task in order."""
        from campaigns.run_one import execute_run  # noqa: PLC0415

        _one_blas_thread_per_worker()
        for task in tasks:
            row = execute_run(task)
            row.setdefault("attempts", 1)
            row["executor"] = self.name
            on_row(row)


# -- Dask: the worker side -----------------------------------------------------------------------------
_THREAD_RUNNERS: dict[int, Runner] = {}


def _thread_runner() -> Runner:
    """This Dask worker thread's run process (started on first use, again after a crash or kill)."""
    key = threading.get_ident()
    runner = _THREAD_RUNNERS.get(key)
    if runner is None or not runner.is_alive():
        # the forking thread may end before the worker: no PDEATHSIG, the watchdog ends the runner
        runner = Runner(mp_context(), None, pdeathsig=False)
        _THREAD_RUNNERS[key] = runner
    return runner


def _drop_thread_runner(runner: Runner) -> None:
    for key, r in list(_THREAD_RUNNERS.items()):
        if r is runner:
            del _THREAD_RUNNERS[key]
    runner.kill()


def run_in_runner(task: dict[str, Any], retries: int, executor: str = "dask") -> dict[str, Any]:
    """Execute ``task`` in this thread's run process, with the supervision of `campaigns.pool`
    (time limit, isolated re-run after a crash, re-run after a lost process). The Dask task."""
    attempt = 1
    while True:
        runner = _thread_runner()
        try:
            runner.send(task, attempt)
        except OSError:                          # died while idle: start another, same attempt
            _drop_thread_runner(runner)
            continue
        row: Any = None
        while True:
            left = runner.deadline - time.monotonic()
            if left <= 0:
                break
            if runner.conn.poll(min(left, 1.0)) or not runner.is_alive():
                row = runner.receive()
                if row == STARTED:
                    row = None
                    continue
                break
        if row is None and runner.is_alive():     # past its deadline: hung in an FMU call
            waited = time.monotonic() - runner.started
            _drop_thread_runner(runner)
            return timeout_row(task, attempt, executor, waited)
        if row is not None:
            row["attempts"] = attempt
            return row
        how, crash = runner.exit_description()
        _drop_thread_runner(runner)
        if not runner.acknowledged:            # lost before it took the task: start another, same attempt
            continue
        rec, again = after_death(task, attempt, how, crash, retries, executor)
        if rec is not None:
            return rec
        assert again is not None
        task = again
        attempt += 1


def _hook_problem(hook: str) -> str:
    """On a worker: "" if ``hook`` imports, else why not."""
    from campaigns.run_one import resolve_hook  # noqa: PLC0415

    try:
        resolve_hook(hook)
    except CampaignError as exc:
        return str(exc)
    return ""


def _store_problem(url: str) -> str:
    """On a worker: "" if the store URL is reachable, else why not."""
    try:
        from campaigns.storage import Location  # noqa: PLC0415

        loc = Location(url)
        if not loc.exists("campaign.json"):
            return f"{url}/campaign.json is not visible from {os.uname().nodename}"
    except Exception as exc:  # noqa: BLE001
        return f"{type(exc).__name__}: {exc}"
    return ""


# -- Dask: the client side -----------------------------------------------------------------------------
#: What fetching a finished run's row raises when the scheduler connection drops meanwhile
#: (``distributed.comm.CommClosedError`` is an OSError): the run is submitted again, not recorded.
_CONNECTION_ERRORS = (OSError, TimeoutError, concurrent.futures.CancelledError, asyncio.CancelledError)


def _release(fut: Any) -> None:
    """Forget a future (a client whose scheduler is gone may fail to say so: nothing to do then)."""
    try:
        fut.release()
    except Exception:  # noqa: BLE001
        pass


class _QuietDistributed:
    """Silence distributed's own connection-loss tracebacks while a campaign runs: the executor
    reports a lost scheduler itself, in one line."""

    NAMES = ("distributed.client", "distributed.batched", "distributed.comm", "distributed.core",
             "distributed.utils")

    def __init__(self) -> None:
        self.levels = {n: logging.getLogger(n).level for n in self.NAMES}
        for n in self.NAMES:
            logging.getLogger(n).setLevel(logging.CRITICAL)

    def restore(self) -> None:
        for n, level in self.levels.items():
            logging.getLogger(n).setLevel(level)


class DaskExecutor:
    """Run the tasks on a Dask distributed scheduler (see the module docstring).

    Parameters
    ----------
    address : str
        Scheduler address (``tcp://HOST:PORT``).
    retries : int
        Re-runs of a run whose process crashed or was lost, and resubmissions of a task whose Dask
        worker died (``KilledWorker``).
    timeout : float
        Seconds to wait for the scheduler when connecting.
    reconnect : float
        Seconds to wait for a lost scheduler (and one worker) to come back before stopping.
    """

    name = "dask"

    def __init__(self, address: str, retries: int = 1, timeout: float = 30.0, reconnect: float = 60.0) -> None:
        self.address = check_scheduler_address(address)
        self.retries = int(retries)
        self.timeout = float(timeout)
        self.reconnect = float(reconnect)

    def _connect(self, timeout: float) -> Any:
        from distributed import Client  # noqa: PLC0415

        try:
            return Client(self.address, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            raise CampaignError(f"cannot connect to the Dask scheduler at {self.address}: {exc}; start one with "
                                "'dask scheduler --host 127.0.0.1 --port PORT'") from exc
        except ValueError as exc:
            raise CampaignError(f"--scheduler {self.address!r}: {exc}; use tcp://HOST:PORT") from exc

    def run(self, tasks: Iterable[dict[str, Any]], on_row: RowCallback) -> None:
        """Run every task; ``on_row`` gets each finished row."""
        try:
            import distributed  # noqa: PLC0415
            from distributed.scheduler import KilledWorker  # noqa: PLC0415
        except ImportError as exc:  # pragma: no cover
            raise CampaignError(f"--scheduler needs dask[distributed] ({exc}); pip install 'dask[distributed]'") from exc
        source: Iterator[dict[str, Any]] = iter(tasks)
        first = next(source, None)
        if first is None:
            return
        again: deque[tuple[dict[str, Any], int]] = deque([(first, 1)])
        quiet = _QuietDistributed()
        client = self._connect(self.timeout)
        try:
            self._check_cluster(client, first)
            inflight: dict[Any, tuple[dict[str, Any], int]] = {}
            generation = [0]
            exhausted = False

            def submit(task: dict[str, Any], attempt: int) -> None:
                fut = client.submit(run_in_runner, task, self.retries, key=f"run-{task['run_id']}-{attempt}-"
                                    f"{generation[0]}", pure=False, retries=0)
                inflight[fut] = (task, attempt)

            limit = self._threads(client)
            while True:
                while len(inflight) < limit:
                    if again:
                        submit(*again.popleft())
                    elif not exhausted:
                        task = next(source, None)
                        if task is None:
                            exhausted = True
                        else:
                            submit(task, 1)
                    else:
                        break
                if not inflight:
                    break
                try:
                    distributed.wait(list(inflight), timeout=1.0, return_when="FIRST_COMPLETED")
                except Exception:  # noqa: BLE001 (timeout, or futures cancelled by a lost scheduler)
                    pass
                done = [f for f in inflight if f.done()]
                lost = client.status != "running"
                for fut in done:
                    task, attempt = inflight.pop(fut)
                    try:
                        kind, value = self._outcome(fut)
                    except _CONNECTION_ERRORS as exc:    # the scheduler went away while the row was fetched
                        logger.warning("run %s: its row could not be fetched (%s); running it again", task["run_id"],
                                       type(exc).__name__)
                        kind, value = "lost", None
                    _release(fut)
                    if kind == "row":
                        value["executor"] = self.name
                        on_row(value)
                    elif kind == "lost":                 # the scheduler was lost: not the run's fault
                        again.append((task, attempt))
                        lost = True
                    elif isinstance(value, KilledWorker) and attempt <= max(1, self.retries):
                        logger.warning("run %s: its Dask worker died (attempt %d); resubmitting", task["run_id"],
                                       attempt)
                        again.append((task, attempt + 1))
                    elif isinstance(value, KilledWorker):
                        on_row(failed_row(task, "failed", "infrastructure", f"Dask worker lost on each of "
                                          f"{attempt} attempts ({value}); a resume runs it again", attempt, self.name))
                    else:
                        on_row(failed_row(task, "failed", "infrastructure", f"{type(value).__name__}: {value}",
                                          attempt, self.name))
                if lost:
                    again.extend(inflight.values())
                    for fut in inflight:
                        _release(fut)
                    inflight.clear()
                    client = self._recover(client)
                    generation[0] += 1
                    try:
                        limit = self._threads(client)
                    except _CONNECTION_ERRORS:             # lost again at once: the next round recovers
                        pass
        finally:
            try:
                client.close(timeout=5)
            except Exception:  # noqa: BLE001 (a client of a lost scheduler may not close cleanly)
                pass
            quiet.restore()

    def _outcome(self, fut: Any) -> tuple[str, Any]:
        """``("row", row)``, ``("lost", None)`` (cancelled by a lost scheduler) or ``("error", exception)``
        of a done future; raises one of `_CONNECTION_ERRORS` when the connection drops meanwhile."""
        if fut.status == "finished":
            return "row", fut.result(timeout=self.timeout)
        if fut.status in ("cancelled", "lost"):
            return "lost", None
        return "error", fut.exception(timeout=self.timeout)

    @staticmethod
    def _threads(client: Any) -> int:
        workers = client.scheduler_info().get("workers", {})
        return max(1, sum(w.get("nthreads", 1) for w in workers.values()))

    def _check_cluster(self, client: Any, task: dict[str, Any]) -> None:
        """Before any run: every worker can import the hook and reach a shared store; warm them."""
        opts = task.get("options", {})
        for check, arg, what in ((_hook_problem, opts.get("hook"), "cannot import the system_hook"),
                                 (_store_problem, opts.get("store"), "cannot reach the store")):
            if not arg:
                continue
            problems = {w: p for w, p in client.run(check, arg).items() if p}
            if problems:
                worker, problem = next(iter(problems.items()))
                raise CampaignError(f"{len(problems)} Dask worker(s) {what} (e.g. {worker}: {problem}); fix the "
                                    "workers' environment before running the campaign")
        try:   # warm every worker in parallel before the first run (imports, BLAS threads)
            client.run(prepare_worker)
        except Exception as exc:  # noqa: BLE001 (the runs themselves report a broken worker)
            logger.warning("could not preload the Dask workers: %s", exc)

    def _recover(self, client: Any) -> Any:
        """Wait for the lost scheduler and a worker to come back; a new client if the old one gave up."""
        deadline = time.monotonic() + self.reconnect
        logger.warning("lost the Dask scheduler at %s; waiting up to %.0f s for it to come back", self.address,
                       self.reconnect)
        while time.monotonic() < deadline:
            if client.status == "running":
                try:
                    client.wait_for_workers(1, timeout=max(1.0, deadline - time.monotonic()))
                    logger.warning("the Dask scheduler at %s is back; resubmitting the runs in flight", self.address)
                    return client
                except (TimeoutError, OSError):
                    break
                except Exception:  # noqa: BLE001 (the connection dropped again)
                    pass
            elif client.status in ("closed", "closing", "failed"):
                try:
                    client.close(timeout=2)
                except Exception:  # noqa: BLE001
                    pass
                try:
                    client = self._connect(min(10.0, max(1.0, deadline - time.monotonic())))
                    continue
                except CampaignError:
                    pass
            time.sleep(0.5)
        try:
            client.close(timeout=2)
        except Exception:  # noqa: BLE001
            pass
        raise CampaignError(f"lost the Dask scheduler at {self.address} and it did not come back within "
                            f"{self.reconnect:.0f} s; the finished runs are stored: run the same command again "
                            "to resume")
