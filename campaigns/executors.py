"""Executors: run campaign tasks on a supervised local process pool or on a Dask cluster.

Both call `campaigns.run_one.execute_run` in worker processes that keep their FMUs loaded between
runs, and report each finished row through ``on_row(row)``.

Local pool (`LocalPoolExecutor`)
    ``concurrent.futures.ProcessPoolExecutor`` (forked workers on POSIX) with at most one task in flight
    per worker. A run that kills its worker (segfault, abort in an FMU) breaks the whole pool
    (``BrokenProcessPool``) without telling which task did it, so the supervisor rebuilds the pool
    and re-runs the tasks that were in flight *one at a time* in a fresh single-worker pool: the
    task that crashes alone is the culprit; it is retried at most ``retries`` times and then
    recorded as failed with the error; the innocent ones simply complete. The campaign continues.

Dask (`DaskExecutor`)
    ``distributed.Client(URL)``; one task per run. A run that kills its worker ends as
    ``KilledWorker`` (after the scheduler's own ``allowed-failures`` attempts); it is resubmitted at
    most ``retries`` times and then recorded as failed. At most one task per worker thread is in
    flight, so that a dying worker takes only its own task with it.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import sys
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from campaigns.errors import CampaignError

logger = logging.getLogger(__name__)

RowCallback = Callable[[dict[str, Any]], None]


def _worker_init(level: int) -> None:
    logging.basicConfig(level=level, format="%(levelname)s %(name)s [worker %(process)d]: %(message)s")
    prepare_worker()


def prepare_worker() -> None:
    """Worker start-up: one BLAS thread and the run's imports (`campaigns.run_one.preload`).

    Called by the local pool's initializer, by `DaskExecutor` on every worker of the cluster when
    a campaign starts, and by ``dask worker --preload campaigns.dask_preload`` when a worker starts.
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


def _call(task: dict[str, Any]) -> dict[str, Any]:
    from campaigns.run_one import execute_run  # noqa: PLC0415

    _one_blas_thread_per_worker()
    return execute_run(task)


def _crashed_row(task: dict[str, Any], error: str, attempts: int, executor: str) -> dict[str, Any]:
    row = {"run_id": task["run_id"], "index": task["index"], "repeat": task["repeat"]}
    row.update({f"p.{k}": v for k, v in task["params"].items()})
    row.update(status="failed", error=error, attempts=attempts, executor=executor)
    return row


class InlineExecutor:
    """Run the tasks one after the other in the calling process (``--workers 0``).

    No crash isolation (a segfaulting FMU takes the campaign down; rerunning resumes it); useful
    for debugging, profiling and short campaigns where a pool's start-up dominates.
    """

    name = "inline"

    def run(self, tasks: list[dict[str, Any]], on_row: RowCallback) -> None:
        """Run every task in order."""
        for task in tasks:
            row = _call(task)
            row.setdefault("attempts", 1)
            row["executor"] = self.name
            on_row(row)


class LocalPoolExecutor:
    """Supervised local process pool (see the module docstring).

    Parameters
    ----------
    workers : int, optional
        Worker processes (default: all cores).
    retries : int
        Re-runs of a task that crashed its worker before it is recorded as failed.
    start_method : str, optional
        ``"fork"`` (default on Linux: workers start at once with the parent's imports;
        the parent never loads FMUs) or ``"spawn"``.
    """

    name = "local"

    def __init__(self, workers: int | None = None, retries: int = 1, start_method: str | None = None) -> None:
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self.retries = int(retries)
        if start_method is None:   # fork on Linux only (macOS system libraries are not fork-safe)
            start_method = "fork" if sys.platform.startswith("linux") else "spawn"
        self._ctx = multiprocessing.get_context(start_method)

    def _pool(self, n: int) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=n, mp_context=self._ctx, initializer=_worker_init,
                                   initargs=(logging.getLogger().getEffectiveLevel(),))

    def run(self, tasks: list[dict[str, Any]], on_row: RowCallback) -> None:
        """Run every task; ``on_row`` gets each finished row (in completion order)."""
        queue = list(reversed(tasks))
        pool = self._pool(self.workers)
        inflight: dict[Any, dict[str, Any]] = {}
        try:
            while queue or inflight:
                broken = False
                while queue and len(inflight) < self.workers:
                    try:  # a worker that died after the last wait breaks the pool here already
                        fut = pool.submit(_call, queue[-1])
                    except BrokenProcessPool:
                        broken = True
                        break
                    inflight[fut] = queue.pop()
                if not broken:
                    done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                    for fut in done:
                        broken = self._harvest(fut, inflight, on_row) or broken
                if broken:
                    for fut in [f for f in inflight if f.done()]:  # finished before the crash
                        self._harvest(fut, inflight, on_row)
                    suspects = list(inflight.values())
                    inflight.clear()
                    pool.shutdown(wait=True, cancel_futures=True)
                    logger.warning("a worker died; re-running %d in-flight run(s) one at a time to find it",
                                   len(suspects))
                    for task in suspects:
                        on_row(self._isolated(task))
                    pool = self._pool(self.workers)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    def _harvest(self, fut: Any, inflight: dict[Any, dict[str, Any]], on_row: RowCallback) -> bool:
        """Hand a finished future's row to ``on_row``; True (and the task kept in flight) when its
        worker died."""
        try:
            row = fut.result()
        except BrokenProcessPool:
            return True
        inflight.pop(fut)
        row.setdefault("attempts", 1)
        row["executor"] = self.name
        on_row(row)
        return False

    def _isolated(self, task: dict[str, Any]) -> dict[str, Any]:
        error = ""
        for attempt in range(1, self.retries + 2):
            pool = self._pool(1)
            try:
                row = pool.submit(_call, task).result()
                row["attempts"] = attempt
                row["executor"] = self.name
                return row
            except BrokenProcessPool as exc:
                error = (f"worker process died while running this run (attempt {attempt} of "
                         f"{self.retries + 1}): {exc}")
                logger.error("run %s: %s", task["run_id"], error)
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
        return _crashed_row(task, error, self.retries + 1, self.name)


class DaskExecutor:
    """Run the tasks on a Dask distributed scheduler (``tcp://HOST:PORT``).

    Parameters
    ----------
    address : str
        Scheduler address.
    retries : int
        Resubmissions of a task that ended in ``KilledWorker``.
    """

    name = "dask"

    def __init__(self, address: str, retries: int = 1, timeout: float = 30.0) -> None:
        self.address = address
        self.retries = int(retries)
        self.timeout = timeout

    def run(self, tasks: list[dict[str, Any]], on_row: RowCallback) -> None:
        """Run every task; ``on_row`` gets each finished row."""
        try:
            from distributed import Client, as_completed  # noqa: PLC0415
            from distributed.scheduler import KilledWorker  # noqa: PLC0415
        except ImportError as exc:  # pragma: no cover
            raise CampaignError(f"--scheduler needs dask[distributed] ({exc}); pip install 'dask[distributed]'") from exc
        try:
            client = Client(self.address, timeout=self.timeout)
        except (OSError, TimeoutError) as exc:
            raise CampaignError(f"cannot connect to the Dask scheduler at {self.address}: {exc}; start one with "
                                "'dask scheduler --host 127.0.0.1 --port PORT'") from exc
        try:
            try:   # warm every worker in parallel before the first run (imports, BLAS threads)
                client.run(prepare_worker)
            except Exception as exc:  # noqa: BLE001 (the runs themselves report a broken worker)
                logger.warning("could not preload the Dask workers: %s", exc)
            attempts: dict[str, int] = {}
            by_key: dict[str, dict[str, Any]] = {}

            def submit(task: dict[str, Any]) -> Any:
                n = attempts.get(task["run_id"], 0) + 1
                attempts[task["run_id"]] = n
                fut = client.submit(_call, task, key=f"run-{task['run_id']}-{n}", pure=False, retries=0)
                by_key[fut.key] = task
                return fut

            # no more tasks in flight than worker threads: a task that kills its worker then takes
            # only itself down (tasks queued on a dying worker count as suspects to the scheduler)
            threads = sum(w.get("nthreads", 1) for w in client.scheduler_info().get("workers", {}).values())
            limit = max(1, threads)
            queue = list(reversed(tasks))
            ac = as_completed([submit(queue.pop()) for _ in range(min(limit, len(queue)))])
            for fut in ac:
                task = by_key.pop(fut.key)
                if queue:
                    ac.add(submit(queue.pop()))
                try:
                    row = fut.result()
                except KilledWorker as exc:
                    n = attempts[task["run_id"]]
                    if n <= self.retries:
                        logger.warning("run %s killed its worker (attempt %d); resubmitting", task["run_id"], n)
                        ac.add(submit(task))
                        continue
                    row = _crashed_row(task, f"worker killed while running this run ({n} attempts): {exc}", n,
                                       self.name)
                except Exception as exc:  # noqa: BLE001
                    row = _crashed_row(task, f"{type(exc).__name__}: {exc}", attempts[task["run_id"]], self.name)
                row["attempts"] = attempts[task["run_id"]]
                row["executor"] = self.name
                on_row(row)
                fut.release()
        finally:
            client.close()
