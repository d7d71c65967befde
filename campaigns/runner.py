"""Run a campaign: expand, skip what is finished, execute, store, export, summarise.

>>> from campaigns import CampaignSpec, run_campaign            # doctest: +SKIP
>>> spec = CampaignSpec.load("my_campaign.toml")                 # doctest: +SKIP
>>> result = run_campaign(spec, "out/my_campaign", workers=2)    # doctest: +SKIP
>>> result.rows[0]["ss_tip_error_rad"]                           # doctest: +SKIP
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from campaigns.executors import DaskExecutor, InlineExecutor, LocalPoolExecutor
from campaigns.spec import CampaignSpec
from campaigns.store import ResultsStore

logger = logging.getLogger(__name__)

#: ``progress(done, total, row)`` after each finished run (``row`` None for the initial call).
Progress = Callable[[int, int, "dict[str, Any] | None"], None]


@dataclass
class CampaignResult:
    """Outcome of `run_campaign`.

    Attributes
    ----------
    out_dir : Path
    rows : list of dict
        One row per run (campaign order).
    files : dict of str to Path
        Exported tables (``csv``, ``parquet``) and ``summary`` when written.
    skipped : int
        Runs already finished in ``out_dir`` before this call (resume).
    wall_s : float
    """

    out_dir: Path
    rows: list[dict[str, Any]]
    files: dict[str, Path] = field(default_factory=dict)
    skipped: int = 0
    wall_s: float = 0.0

    @property
    def failed(self) -> list[dict[str, Any]]:
        """Rows with status ``failed``."""
        return [r for r in self.rows if r.get("status") == "failed"]


def make_executor(workers: int | None = None, scheduler: str | None = None, retries: int = 1) -> Any:
    """`DaskExecutor` for a scheduler URL, `InlineExecutor` for ``workers == 0``, else `LocalPoolExecutor`."""
    if scheduler:
        return DaskExecutor(scheduler, retries=retries)
    if workers == 0:
        return InlineExecutor()
    return LocalPoolExecutor(workers, retries=retries)


def tasks_of(spec: CampaignSpec, out_dir: Path, skip: set[str] | None = None) -> list[dict[str, Any]]:
    """The executor tasks of the runs not in ``skip``."""
    opts = {"fmi": spec.fmi, "hook": spec.system_hook, "record": spec.record, "out_dir": str(out_dir),
            "controller_process": spec.controller_process}
    return [{"run_id": r.run_id, "index": r.index, "repeat": r.repeat, "params": r.params, "options": opts}
            for r in spec.runs() if not skip or r.run_id not in skip]


def run_campaign(spec: CampaignSpec, out_dir: str | Path, *, workers: int | None = None,
                 scheduler: str | None = None, progress: Progress | None = None,
                 executor: Any = None, summarise: bool = True) -> CampaignResult:
    """Run (or resume) ``spec`` into ``out_dir``.

    Parameters
    ----------
    spec : CampaignSpec
    out_dir : path
        Results folder (`campaigns.store`); rerunning into the same folder resumes.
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

    Returns
    -------
    CampaignResult
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    store = ResultsStore(out, spec)
    finished = store.finished_ids()
    tasks = tasks_of(spec, out, finished)
    total = len(spec.runs())
    done = total - len(tasks)
    if done:
        logger.info("resuming campaign '%s': %d of %d runs already finished", spec.name, done, total)
    if progress is not None:
        progress(done, total, None)
    count = [done]

    def on_row(row: dict[str, Any]) -> None:
        store.append(row)
        count[0] += 1
        if row.get("status") == "failed":
            logger.warning("run %s failed: %s", row["run_id"], row.get("error"))
        if progress is not None:
            progress(count[0], total, row)

    if tasks:
        ex = executor or make_executor(workers, scheduler, spec.retries)
        ex.run(tasks, on_row)
    files = store.export()
    rows = store.rows()
    result = CampaignResult(out, rows, files, skipped=done, wall_s=time.perf_counter() - t0)
    if summarise and spec.summary:
        from campaigns.summaries import write_summary  # noqa: PLC0415

        result.files["summary"] = write_summary(spec, rows, out)
    return result
