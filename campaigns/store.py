"""The results folder of a campaign: crash-safe, resumable, exported to CSV and Parquet.

Layout of ``OUT``::

    campaign.json      the campaign (spec + run ids), written once, atomically
    rows.jsonl         append-only: one JSON line per finished run attempt, flushed + fsync'ed
    runs/<run_id>/     per-run time series (results.npz + run.json, each temp file + os.replace)
    results.csv        export: one row per run (the last finished line of each run id)
    results.parquet    the same table in Parquet
    summary.txt        the paper comparison of a built-in campaign (if any)

Killing the process at any moment (SIGKILL included) loses at most the run in progress: a row is
appended only after the run's time series are in place, and a torn last line of ``rows.jsonl``
(killed mid-write) is ignored on reading and cut off before the next append. Resuming skips every
run id that already has a finished row, so nothing is lost or duplicated.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
from pathlib import Path
from typing import Any

from campaigns.errors import ResultsStoreError
from campaigns.spec import CampaignSpec, canonical_json
from cosim.recording import atomic_write

logger = logging.getLogger(__name__)

ROWS_FILE = "rows.jsonl"
SPEC_FILE = "campaign.json"
CSV_FILE = "results.csv"
PARQUET_FILE = "results.parquet"
FINISHED = ("ok", "diverged", "failed")
#: Columns that describe how a run was executed, not what it computed (they differ between
#: executors and between an interrupted and an uninterrupted campaign).
EXECUTION_COLUMNS = ("wall_s", "pid", "attempts", "executor")


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` all or nothing (see `cosim.recording.atomic_write`)."""
    atomic_write(path, lambda f: f.write(text), binary=False)


class ResultsStore:
    """The results folder of one campaign.

    Parameters
    ----------
    folder : path
        Output folder (created).
    spec : CampaignSpec, optional
        The campaign; when given, the folder is bound to it (``campaign.json``) and a folder
        written by a different campaign is refused.
    """

    def __init__(self, folder: str | Path, spec: CampaignSpec | None = None) -> None:
        self.folder = Path(folder)
        self.rows_path = self.folder / ROWS_FILE
        if spec is not None:
            self._bind(spec)
        elif not self.rows_path.is_file():
            raise ResultsStoreError(f"{self.folder} is not a campaign results folder (no {ROWS_FILE})")

    def _bind(self, spec: CampaignSpec) -> None:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            (self.folder / "runs").mkdir(exist_ok=True)
        except OSError as exc:
            raise ResultsStoreError(f"cannot create results folder {self.folder}: {exc}") from exc
        doc = {"spec": spec.to_dict(), "run_ids": [r.run_id for r in spec.runs()]}
        path = self.folder / SPEC_FILE
        if path.is_file():
            try:
                old = json.loads(path.read_text())
            except (OSError, ValueError) as exc:
                raise ResultsStoreError(f"{path} is unreadable ({exc}); use a new --out folder") from exc
            if canonical_json(old.get("spec")) != canonical_json(json.loads(canonical_json(doc["spec"]))):
                raise ResultsStoreError(
                    f"{self.folder} holds results of another campaign ('{old.get('spec', {}).get('campaign', {}).get('name')}'"
                    f" or different settings): use a new --out folder to run '{spec.name}'"
                )
        else:
            atomic_write_text(path, json.dumps(doc, indent=1, default=str))
        if not self.rows_path.exists():
            with open(self.rows_path, "a"):
                pass
        for stale in self.folder.glob("runs/*/.*.tmp"):   # temp files of a killed run: never read
            try:
                stale.unlink()
            except OSError:
                pass

    # -- reading ---------------------------------------------------------------------------------
    def lines(self) -> list[dict[str, Any]]:
        """Every complete line of ``rows.jsonl`` (a torn last line is skipped)."""
        try:
            raw = self.rows_path.read_bytes()
        except OSError as exc:
            raise ResultsStoreError(f"cannot read {self.rows_path}: {exc}") from exc
        out = []
        end = raw.rfind(b"\n")
        for n, line in enumerate(raw[: end + 1].splitlines()):
            if not line.strip():
                continue
            try:
                out.append(json.loads(line))
            except ValueError as exc:
                raise ResultsStoreError(f"{self.rows_path}: line {n + 1} is corrupt ({exc})") from exc
        return out

    def rows(self) -> list[dict[str, Any]]:
        """One row per finished run id (its last finished line), in campaign order."""
        last: dict[str, dict[str, Any]] = {}
        for row in self.lines():
            if row.get("status") in FINISHED:
                last[row["run_id"]] = row
        return sorted(last.values(), key=lambda r: (r.get("index", 0), r["run_id"]))

    def finished_ids(self) -> set[str]:
        """Run ids with a finished row."""
        return {r["run_id"] for r in self.rows()}

    # -- writing ---------------------------------------------------------------------------------
    def append(self, row: dict[str, Any]) -> None:
        """Append one row durably (write, flush, fsync); cuts a torn last line off first."""
        text = json.dumps(row, default=_json_default, allow_nan=True) + "\n"
        with open(self.rows_path, "r+b") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            if size:
                f.seek(size - 1)
                if f.read(1) != b"\n":
                    f.seek(0)
                    data = f.read()
                    keep = data.rfind(b"\n") + 1
                    logger.warning("%s: dropping a torn last line (%d bytes)", self.rows_path, size - keep)
                    f.truncate(keep)
            f.seek(0, os.SEEK_END)
            f.write(text.encode())
            f.flush()
            os.fsync(f.fileno())

    # -- export ----------------------------------------------------------------------------------
    def export(self) -> dict[str, Path]:
        """Write ``results.csv`` and ``results.parquet`` (atomically) from the finished rows."""
        rows = self.rows()
        cols = columns_of(rows)
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({c: _csv_value(r.get(c)) for c in cols})
        csv_path = self.folder / CSV_FILE
        atomic_write_text(csv_path, buf.getvalue())
        out = {"csv": csv_path}
        try:
            import pyarrow as pa  # noqa: PLC0415
            import pyarrow.parquet as pq  # noqa: PLC0415
        except ImportError:  # pragma: no cover
            logger.warning("pyarrow is not installed: no Parquet export")
            return out
        table = pa.table({c: _arrow_column([r.get(c) for r in rows]) for c in cols})
        pq_path = self.folder / PARQUET_FILE
        atomic_write(pq_path, lambda f: pq.write_table(table, f), binary=True)
        out["parquet"] = pq_path
        return out


def columns_of(rows: list[dict[str, Any]]) -> list[str]:
    """Column order: ids, parameters (``p.*``), then the rest in first-seen order."""
    seen: dict[str, None] = {}
    for r in rows:
        for k in r:
            seen.setdefault(k, None)
    keys = list(seen)
    head = [k for k in ("run_id", "index", "repeat", "status", "error") if k in seen]
    params = sorted(k for k in keys if k.startswith("p."))
    rest = [k for k in keys if k not in head and k not in params]
    return head + params + rest


def _csv_value(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return v


def _arrow_column(values: list[Any]) -> Any:
    import pyarrow as pa  # noqa: PLC0415

    kinds = {type(v) for v in values if v is not None}
    if kinds <= {bool}:
        return pa.array(values, type=pa.bool_())
    if kinds <= {int} and kinds:
        return pa.array(values, type=pa.int64())
    if kinds <= {int, float} and kinds:
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    return pa.array([None if v is None else str(v) for v in values], type=pa.string())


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
