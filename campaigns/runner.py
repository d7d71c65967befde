"""Run a campaign: expand, skip what is finished, execute, store, export, summarise.

>>> from campaigns import CampaignSpec, run_campaign            # doctest: +SKIP
>>> spec = CampaignSpec.load("my_campaign.toml")                 # doctest: +SKIP
>>> result = run_campaign(spec, "out/my_campaign", workers=2)    # doctest: +SKIP
>>> result.rows[0]["ss_tip_error_rad"]                           # doctest: +SKIP
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from campaigns.errors import CampaignError
from campaigns.executors import DaskExecutor, InlineExecutor, LocalPoolExecutor
from campaigns.spec import CampaignSpec
from campaigns.storage import Location
from campaigns.store import ResultsStore

logger = logging.getLogger(__name__)

#: ``progress(done, total, row)`` after each finished run (``row`` None for the initial call).
Progress = Callable[[int, int, "dict[str, Any] | None"], None]


@dataclass
class CampaignResult:
    """Outcome of `run_campaign`.

    Attributes
    ----------
    out_dir : Path or str
        The results store (a folder, or the URL it was given as).
    files : dict of str to Path
        Exported tables (``csv``, ``parquet``) and ``summary`` when written.
    skipped : int
        Runs already finished in ``out_dir`` before this call (resume).
    wall_s : float
    counts : dict of str to int
        Runs per status (``ok``, ``diverged``, ``failed``, ``timeout``).
    rows : list of dict
        One row per run (campaign order), read from the store when first asked for (a
        100,000-run campaign never needs them in memory).
    """

    out_dir: Any
    files: dict[str, Any] = field(default_factory=dict)
    skipped: int = 0
    wall_s: float = 0.0
    counts: dict[str, int] = field(default_factory=dict)
    _rows: list[dict[str, Any]] | None = None

    @property
    def rows(self) -> list[dict[str, Any]]:
        """One row per run, in campaign order (loaded from the store once)."""
        if self._rows is None:
            self._rows = ResultsStore(self.out_dir).rows()
        return self._rows

    @property
    def failed(self) -> list[dict[str, Any]]:
        """Rows with status ``failed`` or ``timeout``."""
        if not (self.counts.get("failed") or self.counts.get("timeout")) and self._rows is None:
            return []
        return [r for r in self.rows if r.get("status") in ("failed", "timeout")]


def make_executor(workers: int | None = None, scheduler: str | None = None, retries: int = 1,
                  reconnect: float = 60.0) -> Any:
    """`DaskExecutor` for a scheduler URL, `InlineExecutor` for ``workers == 0``, else `LocalPoolExecutor`.

    Raises
    ------
    CampaignError
        ``workers`` is negative or ``scheduler`` is not a scheduler address.
    """
    if scheduler:
        return DaskExecutor(scheduler, retries=retries, reconnect=reconnect)
    if workers is not None and (isinstance(workers, bool) or int(workers) < 0):
        raise CampaignError(f"--workers {workers}: use a positive number of worker processes, or 0 to run in this "
                            "process")
    if workers == 0:
        return InlineExecutor()
    return LocalPoolExecutor(workers, retries=retries)


def tasks_of(spec: CampaignSpec, out_dir: Any, skip: set[str] | None = None,
             run_timeout: float | None = None) -> Iterator[dict[str, Any]]:
    """The executor tasks of the runs not in ``skip``, one at a time.

    ``out_dir``: the store; when it is shared (`campaigns.storage.Location.shared`) the workers
    write the series themselves, else they send them back with the row. ``run_timeout``: the
    wall-clock limit of every run (default: `CampaignSpec.run_timeout`).
    """
    loc = out_dir if isinstance(out_dir, Location) else Location(out_dir)
    opts = {"fmi": spec.fmi, "hook": spec.system_hook, "record": spec.record,
            "store": loc.url if loc.shared else None, "controller_process": spec.controller_process}
    fixed = float(run_timeout) if run_timeout is not None else (float(spec.timeout_s) if spec.timeout_s else None)
    for r in spec.iter_runs():
        if skip and r.run_id in skip:
            continue
        timeout = fixed if fixed is not None else spec.run_timeout(r.params)
        yield {"run_id": r.run_id, "index": r.index, "repeat": r.repeat, "params": r.params,
               "options": dict(opts, timeout=timeout)}


def run_campaign(spec: CampaignSpec, out_dir: str | Path, *, workers: int | None = None,
                 scheduler: str | None = None, progress: Progress | None = None,
                 executor: Any = None, summarise: bool = True, retry_failed: bool = False,
                 run_timeout: float | None = None, reconnect: float = 60.0) -> CampaignResult:
    """Run (or resume) ``spec`` into ``out_dir``.

    Parameters
    ----------
    spec : CampaignSpec
    out_dir : path or URL
        Results store (`campaigns.store`: a local folder, or an fsspec URL such as
        ``s3://bucket/campaign``); rerunning into the same store resumes. It is locked while the
        campaign runs: a second campaign process on it is refused.
    workers : int, optional
        Local worker processes (default: all cores; 0: run in this process, no crash isolation).
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a Dask scheduler instead of the local pool.
    progress : callable, optional
        See `Progress`.
    executor : object, optional
        Anything with ``run(tasks, on_row)`` (overrides ``workers``/``scheduler``).
    summarise : bool
        Write ``summary.txt`` for campaigns with a ``summary`` (built-in paper campaigns).
    retry_failed : bool
        Also run again the runs recorded ``failed`` or ``timeout`` (infrastructure failures are
        always run again).
    run_timeout : float, optional
        Wall-clock limit of every run [s] (default: the campaign's ``timeout_s``, else derived from
        each run's duration: `campaigns.spec.default_timeout`).
    reconnect : float
        Dask: seconds to wait for a lost scheduler to come back before stopping (resumable).

    Returns
    -------
    CampaignResult

    Raises
    ------
    CampaignError
        The store is in use or belongs to another campaign, the executor options are invalid, the
        Dask scheduler was lost for good (the store is resumable).
    """
    t0 = time.perf_counter()
    ex = executor or make_executor(workers, scheduler, spec.retries, reconnect)
    store = ResultsStore(out_dir, spec, lock=True)
    try:
        finished = store.finished_ids(retry_failed=retry_failed)
        total = spec.count()
        done = len(finished)
        if done:
            logger.info("resuming campaign '%s': %d of %d runs already finished", spec.name, done, total)
        if progress is not None:
            progress(done, total, None)
        count = [done]

        def on_row(row: dict[str, Any]) -> None:
            blob = row.pop("_series", None)
            if blob is not None:          # the worker sent its series back: in place before the row
                store.put_series(row["run_id"], blob)
            store.append(row)
            count[0] += 1
            if row.get("status") in ("failed", "timeout"):
                logger.warning("run %s %s (%s): %s", row["run_id"], row["status"], row.get("failure"), row.get("error"))
            if progress is not None:
                progress(count[0], total, row)

        ex.run(tasks_of(spec, store.location, finished, run_timeout), on_row)
        store.ledger.close()
        exported = store.export()
        counts = exported.pop("counts", {})
        result = CampaignResult(out_dir, exported, skipped=done, wall_s=time.perf_counter() - t0, counts=counts)
        if summarise and spec.summary and store.folder is not None:
            from campaigns.summaries import write_summary  # noqa: PLC0415

            result.files["summary"] = write_summary(spec, result.rows, store.folder)
        elif summarise and spec.summary:
            logger.info("summary.txt is written into local results folders only (not %s)", store.location)
    finally:
        store.close()
    result.wall_s = time.perf_counter() - t0
    return result
