"""The results store of a campaign: crash-safe, resumable, on a local folder or any fsspec URL.

Layout of ``OUT`` (a folder, or a URL such as ``s3://bucket/campaign``; `campaigns.storage`)::

    campaign.json      the campaign (spec + number of runs), written once, atomically
    rows.jsonl         the ledger: one JSON line per finished run attempt (``rows/*.jsonl`` segments
                       on file systems that cannot append)
    runs/<run_id>.flxs each run's compact series (`campaigns.series`), written atomically
    results.csv        export: one row per run (the last finished line of each run id)
    results.parquet    the same table in Parquet
    summary.txt/.json  the paper comparison of a built-in campaign (if any)
    .lock              held by the campaign process using the store (its PID inside)

A row is appended only after the run's series are in place, and a torn last line of the ledger is
ignored on reading and cut off before the next append, so killing the process at any moment
(SIGKILL included) loses at most the runs in progress. Resuming skips every run id with a
finished row, except runs whose failure is ``infrastructure`` (the scheduler or a worker was lost,
a worker could not import the hook): those are run again, as are every failed and timed-out run
with ``retry_failed``. A corrupt line elsewhere (a disk fault, an edit) is refused with a pointer
to `ResultsStore.repair` (``flexlink campaign repair OUT``), which drops it so that its run is redone.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from campaigns.errors import ResultsStoreError
from campaigns.series import SUFFIX, to_run_result
from campaigns.spec import CampaignSpec, canonical_json
from campaigns.storage import ROWS_FILE, FolderLock, Location, open_ledger
from cosim.recording import atomic_write

logger = logging.getLogger(__name__)

SPEC_FILE = "campaign.json"
CSV_FILE = "results.csv"
PARQUET_FILE = "results.parquet"
RUNS_DIR = "runs"
#: Statuses of a finished run attempt.
FINISHED = ("ok", "diverged", "failed", "timeout")
#: Failure kinds (the ``failure`` column of a failed or timed-out row).
FAILURE_KINDS = ("model", "timeout", "infrastructure")
#: Columns that describe how a run was executed or stored, not what it computed (they differ
#: between executors, storage modes and between an interrupted and an uninterrupted campaign).
EXECUTION_COLUMNS = ("wall_s", "pid", "attempts", "executor", "series_bytes")
#: Keys of ``[campaign]`` that may change between a campaign and its resume.
EXECUTION_KEYS = ("timeout_s",)


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` all or nothing (see `cosim.recording.atomic_write`)."""
    atomic_write(Path(path), lambda f: f.write(text), binary=False)


def _binding(spec_dict: dict[str, Any]) -> str:
    head = {k: v for k, v in spec_dict.get("campaign", {}).items() if k not in EXECUTION_KEYS}
    return canonical_json(json.loads(canonical_json(dict(spec_dict, campaign=head))))


class ResultsStore:
    """The results store of one campaign (see the module docstring).

    Parameters
    ----------
    folder : str or path
        A local folder or an fsspec URL (created).
    spec : CampaignSpec, optional
        The campaign; when given, the store is bound to it (``campaign.json``) and a store written
        by a different campaign is refused.
    lock : bool
        Take the store's lock (`campaigns.storage.FolderLock`) for this object's lifetime
        (`close`): a second campaign process on the same store is refused, naming the holder's PID.
    """

    def __init__(self, folder: str | os.PathLike[str], spec: CampaignSpec | None = None, lock: bool = False) -> None:
        self.location = Location(folder)
        self.folder = self.location.local_path if self.location.local else None
        self.ledger = open_ledger(self.location)
        self.rows_path = self.folder / ROWS_FILE if self.folder is not None else None
        self._lock: FolderLock | None = None
        if spec is not None:
            self.location.makedirs()
            if lock:
                self._lock = FolderLock(self.location)
                self._lock.acquire()
            try:
                self._bind(spec)
            except BaseException:
                self.close()
                raise
        elif not self.ledger.exists():
            raise ResultsStoreError(f"{self.location} is not a campaign results folder (no {ROWS_FILE})")

    def _bind(self, spec: CampaignSpec) -> None:
        self.location.makedirs(RUNS_DIR)
        doc = {"spec": spec.to_dict(), "runs": spec.count()}
        if self.location.exists(SPEC_FILE):
            try:
                old = json.loads(self.location.read_bytes(SPEC_FILE))
            except (ResultsStoreError, ValueError) as exc:
                raise ResultsStoreError(f"{self.location.path(SPEC_FILE)} is unreadable ({exc}); use a new --out "
                                        "folder") from exc
            if _binding(old.get("spec", {})) != _binding(doc["spec"]):
                raise ResultsStoreError(
                    f"{self.location} holds results of another campaign ('{old.get('spec', {}).get('campaign', {}).get('name')}'"
                    f" or different settings): use a new --out folder to run '{spec.name}'"
                )
        else:
            self.location.write_atomic(SPEC_FILE, json.dumps(doc, indent=1, default=str).encode())
        self.ledger.create()
        self._remove_stale_temp_files()

    def _remove_stale_temp_files(self) -> None:
        """Temp files of a killed writer are never read: remove them."""
        for rel in (RUNS_DIR, ""):
            for name in self.location.list(rel):
                if name.endswith(".tmp") and (name.startswith(".") or not self.location.local):
                    self.location.remove(f"{rel}/{name}" if rel else name)

    def close(self) -> None:
        """Write what is buffered and release the lock."""
        try:
            self.ledger.close()
        finally:
            if self._lock is not None:
                self._lock.release()
                self._lock = None

    def __enter__(self) -> "ResultsStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- reading ---------------------------------------------------------------------------------
    def iter_lines(self) -> Iterator[dict[str, Any]]:
        """Every complete line of the ledger, parsed (a torn last line is skipped).

        Raises
        ------
        ResultsStoreError
            A line is corrupt; the message says how to repair the store.
        """
        for n, raw in self.ledger.raw_lines():
            if not raw.strip():
                continue
            yield self._parse(n, raw)

    def _parse(self, n: int, raw: bytes) -> dict[str, Any]:
        try:
            row = json.loads(raw)
            if not isinstance(row, dict) or "run_id" not in row:
                raise ValueError("not a row object")
            return row
        except ValueError as exc:
            raise ResultsStoreError(
                f"{self.location}: ledger line {n} is corrupt ({exc}); run 'flexlink campaign repair "
                f"{self.location}' to drop it (its run is redone by the next 'campaign run')") from None

    def lines(self) -> list[dict[str, Any]]:
        """Every complete line of the ledger (see `iter_lines`)."""
        return list(self.iter_lines())

    def rows(self, columns: tuple[str, ...] | None = None, prefixes: tuple[str, ...] = ()) -> list[dict[str, Any]]:
        """One row per finished run id (its last finished line), in campaign order.

        ``columns`` / ``prefixes``: keep only these keys and the keys starting with these prefixes
        (``run_id`` always; the report of a 100,000-run campaign needs few columns).
        """
        last: dict[str, dict[str, Any]] = {}
        for row in self.iter_lines():
            if row.get("status") in FINISHED:
                if columns is not None:
                    row = {k: v for k, v in row.items()
                           if k == "run_id" or k in columns or (prefixes and k.startswith(prefixes))}
                last[row["run_id"]] = row
        return sorted(last.values(), key=lambda r: (r.get("index", 0), r["run_id"]))

    def finished_ids(self, retry_failed: bool = False) -> set[str]:
        """Run ids a resume skips: a finished last line that is not an ``infrastructure`` failure
        (with ``retry_failed``: only ``ok`` and ``diverged`` rows)."""
        last: dict[str, tuple[str, str]] = {}
        for row in self.iter_lines():
            if row.get("status") in FINISHED:
                last[row["run_id"]] = (row["status"], str(row.get("failure", "")))
        keep = ("ok", "diverged") if retry_failed else FINISHED
        return {rid for rid, (status, failure) in last.items() if status in keep and failure != "infrastructure"}

    # -- writing ---------------------------------------------------------------------------------
    def append(self, row: dict[str, Any]) -> None:
        """Append one row to the ledger (see `campaigns.storage` for durability)."""
        self.ledger.append((json.dumps(row, default=_json_default, allow_nan=True) + "\n").encode())
        if self._lock is not None:
            self._lock.heartbeat()

    # -- series ----------------------------------------------------------------------------------
    @staticmethod
    def series_name(run_id: str) -> str:
        """Path of a run's series in the store."""
        return f"{RUNS_DIR}/{run_id}{SUFFIX}"

    def put_series(self, run_id: str, data: bytes) -> None:
        """Store a run's series (`campaigns.series.encode`), atomically."""
        self.location.write_atomic(self.series_name(run_id), data)

    def has_series(self, run_id: str) -> bool:
        """Whether the run has stored series (or a legacy ``runs/<id>/`` folder)."""
        return self.location.exists(self.series_name(run_id)) or self.location.exists(f"{RUNS_DIR}/{run_id}/run.json")

    def series_bytes(self, run_id: str) -> bytes:
        """The stored series file of a run."""
        return self.location.read_bytes(self.series_name(run_id))

    def load_series(self, run_id: str) -> Any:
        """A run's stored series as a `cosim.recording.RunResult` (``result["plant.phi1"]``).

        Raises
        ------
        ResultsStoreError
            The run has no (readable) series.
        """
        name = self.series_name(run_id)
        if not self.location.exists(name) and self.folder is not None and (self.folder / RUNS_DIR / run_id).is_dir():
            from cosim.recording import load_run  # noqa: PLC0415 (stores written before the compact format)

            return load_run(self.folder / RUNS_DIR / run_id)
        try:
            return to_run_result(self.location.read_bytes(name))
        except ResultsStoreError as exc:
            raise ResultsStoreError(f"series of run {run_id} in {self.location}: {exc}") from None

    # -- export ----------------------------------------------------------------------------------
    def export(self) -> dict[str, Any]:
        """Write ``results.csv`` and ``results.parquet`` from the ledger (streamed, atomically).

        Returns
        -------
        dict
            ``csv`` / ``parquet``: where they are; ``counts``: rows per status.
        """
        from campaigns.export import export_tables  # noqa: PLC0415

        return export_tables(self)

    def write_text(self, rel: str, text: str) -> str:
        """Write a text file into the store atomically; returns its path."""
        self.location.write_atomic(rel, text.encode())
        return self.location.path(rel)

    # -- repair ----------------------------------------------------------------------------------
    def repair(self) -> dict[str, Any]:
        """Drop corrupt and torn ledger lines (their runs are redone by the next ``campaign run``),
        rows whose stored series is missing or unreadable, and stale temp files.

        Returns
        -------
        dict
            ``lines`` (kept), ``dropped`` (line numbers and reasons), ``backup`` (the dropped bytes).

        Raises
        ------
        ResultsStoreError
            A campaign process is using the store (its lock is held): repair after it ends.
        """
        if self._lock is not None:
            return self._repair()
        lock = FolderLock(self.location)
        lock.acquire()                  # never rewrite the ledger under a running campaign
        try:
            return self._repair()
        finally:
            lock.release()

    def _repair(self) -> dict[str, Any]:
        self.ledger.close()
        keep: list[bytes] = []
        dropped: list[tuple[int, str]] = []
        bad = b""
        raw_all = list(self.ledger.raw_lines())
        torn = self._torn_tail()
        for n, raw in raw_all:
            if not raw.strip():
                continue
            try:
                row = self._parse(n, raw)
            except ResultsStoreError:
                dropped.append((n, "corrupt JSON"))
                bad += raw
                continue
            if (row.get("series_bytes") or 0) > 0 and row.get("status") in FINISHED:
                try:
                    data = self.series_bytes(row["run_id"])
                    from campaigns.series import decode  # noqa: PLC0415

                    decode(data)
                except ResultsStoreError:
                    dropped.append((n, f"series of run {row['run_id']} missing or unreadable"))
                    bad += raw
                    continue
            keep.append(raw)
        if torn:
            dropped.append((len(raw_all) + 1, "torn last line"))
            bad += torn
        backup = None
        if dropped:
            backup = f"rows.dropped-{time.strftime('%Y%m%d-%H%M%S')}.jsonl"
            self.location.write_atomic(backup, bad)
            self.ledger.rewrite(keep)
        self._remove_stale_temp_files()
        return {"lines": len(keep), "dropped": dropped, "backup": self.location.path(backup) if backup else None}

    def _torn_tail(self) -> bytes:
        if self.rows_path is None or not self.rows_path.is_file():
            return b""
        data = self.rows_path.read_bytes()
        return data[data.rfind(b"\n") + 1:]


def _json_default(obj: Any) -> Any:
    import numpy as np  # noqa: PLC0415

    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    return str(obj)


def comparable(row: dict[str, Any]) -> dict[str, Any]:
    """``row`` without the execution columns, NaN made comparable (for equality tests)."""
    out = {}
    for k, v in row.items():
        if k in EXECUTION_COLUMNS:
            continue
        out[k] = "nan" if isinstance(v, float) and math.isnan(v) else v
    return out
