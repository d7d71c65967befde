"""Recorded results of a run and their files.

A run folder holds ``results.npz`` (one array per recorded column, plus ``time``: float64, except
64-bit integer columns (Int64, UInt64, FMI 3 Enumeration), which are stored exactly as int64 /
uint64; Boolean and the other integer types are stored as float64, exactly; every column's declared
type is in ``run.json`` under ``column_types``) and
``run.json`` (FMU names and sha256 checksums, start values, seeds, package version, master
settings, timing, outcome). Both are written to a temporary file first and moved into place with
``os.replace``, so a killed run never leaves a half-written file.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import CosimError

logger = logging.getLogger(__name__)

RESULTS_FILE = "results.npz"
METADATA_FILE = "run.json"


@dataclass
class RunResult:
    """Time series recorded by the master plus run metadata.

    Attributes
    ----------
    time : numpy.ndarray
        Recorded communication points [s], shape (n,).
    columns : list of str
        Column names (``instance.variable``; controller commands as ``port.<name>``).
    data : numpy.ndarray
        Shape (n, len(columns)), float64.
    metadata : dict
        See the module docstring.
    complete : bool
        False when the run stopped early because of a failure (the data ends at the failure).
    exact : dict of str to numpy.ndarray
        64-bit integer columns, exactly (int64 / uint64); ``data`` holds them rounded to float64.
    column_types : dict of str to str
        Declared FMI type of every column.
    termination : dict or None
        Set when an FMU asked to end the simulation: ``instance``, ``function``, ``time``, ``reason``.
    """

    time: np.ndarray
    columns: list[str]
    data: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)
    complete: bool = True
    exact: dict[str, np.ndarray] = field(default_factory=dict)
    column_types: dict[str, str] = field(default_factory=dict)
    termination: dict[str, Any] | None = None

    def __getitem__(self, column: str) -> np.ndarray:
        """The recorded series ``column`` (``"time"`` gives the time axis; 64-bit integer columns
        come back exactly, as int64 / uint64)."""
        if column == "time":
            return self.time
        if column in self.exact:
            return self.exact[column]
        try:
            return self.data[:, self.columns.index(column)]
        except ValueError:
            raise KeyError(f"'{column}' was not recorded; recorded: {', '.join(self.columns)}") from None

    def save(self, folder: str | Path) -> Path:
        """Write ``results.npz`` and ``run.json`` into ``folder`` (created), atomically.

        Returns
        -------
        pathlib.Path
            The folder.
        """
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        arrays = {"time": self.time}
        for i, name in enumerate(self.columns):
            arrays[name] = self.exact.get(name, self.data[:, i])
        atomic_write(folder / RESULTS_FILE, lambda f: np.savez(f, **arrays), binary=True)
        meta = dict(self.metadata)
        meta["complete"] = self.complete
        meta["columns"] = list(self.columns)
        if self.column_types:
            meta["column_types"] = dict(self.column_types)
        if self.termination is not None:
            meta["termination"] = dict(self.termination)
        meta["rows"] = int(len(self.time))
        atomic_write(
            folder / METADATA_FILE,
            lambda f: f.write(json.dumps(meta, indent=2, default=_json_default)),
            binary=False,
        )
        logger.info("saved %d rows x %d columns to %s", len(self.time), len(self.columns), folder)
        return folder


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux ``MemAvailable``), None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_recording_fits(rows: int, columns: int, fraction: float = 0.8) -> None:
    """Refuse a recording of ``rows`` x ``columns`` float64 values that memory cannot hold.

    Raises
    ------
    CosimError
        With the size needed, the memory available and what to change.
    """
    need = rows * columns * 8
    avail = available_memory()
    if avail is not None and need > fraction * avail:
        raise CosimError(
            f"the run would record {rows:,} rows x {columns} columns = {need / 2**30:.1f} GiB, more than the "
            f"{avail / 2**30:.1f} GiB of memory available; shorten the run, record fewer variables, or record "
            "every k-th point (recording.every)"
        )


def load_run(folder: str | Path) -> RunResult:
    """Read a run folder written by `RunResult.save`."""
    folder = Path(folder)
    try:
        meta = json.loads((folder / METADATA_FILE).read_text())
        with np.load(folder / RESULTS_FILE) as npz:
            time = npz["time"]
            cols = list(meta["columns"])
            series = {c: npz[c] for c in cols}
        exact = {c: a for c, a in series.items() if a.dtype.kind in "iu" and a.dtype.itemsize == 8}
        data = (np.column_stack([a.astype(np.float64) for a in series.values()]) if cols
                else np.empty((len(time), 0)))
    except (OSError, KeyError, ValueError) as exc:
        raise CosimError(f"{folder} is not a readable run folder ({exc})") from exc
    return RunResult(time, cols, data, meta, bool(meta.get("complete", True)), exact,
                     dict(meta.get("column_types", {})), meta.get("termination"))


def atomic_write(path: Path, write: Callable[[Any], Any], binary: bool) -> None:
    """Write ``path`` all or nothing: ``write(file)`` into a temporary file beside it, fsync,
    ``os.replace``. A reader (or a process killed with SIGKILL) never sees a partial file."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb" if binary else "w") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (Path, bytes)):
        return str(obj)
    return repr(obj)
