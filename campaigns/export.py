"""Tables and series out of a results store, streamed (a 100,000-run campaign fits in little memory).

`export_tables`: ``results.csv`` and ``results.parquet``, one row per run, from the ledger alone
(two passes: an index of the last finished line of every run id, then the lines in campaign order,
in batches). `export_series` (``flexlink campaign export DIR --format parquet|csv|netcdf``): every
stored series of the campaign in one columnar file, long format (``run_id``, ``index``, ``time``
and the recorded columns), for pandas / xarray; NetCDF (version 3, via scipy) as ``(run, time)``
arrays with the numeric parameters as ``(run,)`` variables.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from campaigns.errors import CampaignError
from cosim.recording import atomic_write
from campaigns.series import decode, read_header

logger = logging.getLogger(__name__)

BATCH = 5000
FORMATS = ("parquet", "csv", "netcdf")
_SERIES_FILES = {"parquet": "series.parquet", "csv": "series.csv", "netcdf": "series.nc"}


def _atomic_stream(store: Any, rel: str, write: Callable[[Any], None]) -> str:
    """Write ``rel`` of the store through ``write(binary file)`` all or nothing; returns its path."""
    loc = store.location
    if loc.local:
        final = Path(loc.path(rel))
        atomic_write(final, write, binary=True)
        return str(final)
    tmp = loc.path(f"{rel}.tmp")
    with loc.fs.open(tmp, "wb") as f:
        write(f)
    loc.fs.mv(tmp, loc.path(rel))
    return loc.path(rel)


class _Index:
    """Pass 1 over the ledger: the last finished line of each run id, column order and kinds; then
    `ordered` copies those lines to a scratch file once and reads them back in campaign order."""

    def __init__(self, store: Any) -> None:
        from campaigns.store import FINISHED  # noqa: PLC0415

        self.store = store
        self.chosen: dict[str, tuple[int, int]] = {}       # run id -> (campaign index, raw line number)
        self.kinds: dict[str, set[type]] = {}
        status_of: dict[str, str] = {}
        for n, raw in store.ledger.raw_lines():
            if not raw.strip():
                continue
            row = store._parse(n, raw)
            if row.get("status") not in FINISHED:
                continue
            rid = row["run_id"]
            self.chosen[rid] = (int(row.get("index", 0)), n)
            status_of[rid] = row["status"]
            for k, v in row.items():
                kinds = self.kinds.setdefault(k, set())
                if v is not None:
                    kinds.add(type(v))
        self.counts: dict[str, int] = {}
        for st in status_of.values():
            self.counts[st] = self.counts.get(st, 0) + 1
        keys = list(self.kinds)
        head = [k for k in ("run_id", "index", "repeat", "status", "failure", "error") if k in self.kinds]
        params = sorted(k for k in keys if k.startswith("p."))
        self.columns = head + params + [k for k in keys if k not in head and k not in params]

    def ordered(self) -> Iterator[list[dict[str, Any]]]:
        """The chosen rows in campaign order, in batches of `BATCH` (bounded memory)."""
        wanted = {line for _, line in self.chosen.values()}
        where: dict[int, tuple[int, int]] = {}
        with tempfile.TemporaryFile() as scratch:
            for n, raw in self.store.ledger.raw_lines():
                if n in wanted:
                    where[n] = (scratch.tell(), len(raw))
                    scratch.write(raw)
            order = sorted(self.chosen.items(), key=lambda kv: (kv[1][0], kv[0]))
            for start in range(0, len(order), BATCH):
                batch = []
                for _, (_, line) in order[start:start + BATCH]:
                    off, size = where[line]
                    scratch.seek(off)
                    batch.append(json.loads(scratch.read(size)))
                yield batch


def _kind(kinds: set[type]) -> str:
    if kinds and kinds <= {bool}:
        return "bool"
    if kinds and kinds <= {int}:
        return "int"
    if kinds and kinds <= {int, float}:
        return "float"
    return "str"


def _arrow_array(values: list[Any], kind: str) -> Any:
    import pyarrow as pa  # noqa: PLC0415

    if kind == "bool":
        return pa.array(values, type=pa.bool_())
    if kind == "int":
        return pa.array(values, type=pa.int64())
    if kind == "float":
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    return pa.array([None if v is None else (v if isinstance(v, str) else json.dumps(v) if isinstance(v, (list, dict))
                                             else str(v)) for v in values], type=pa.string())


def _csv_value(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return v


def export_tables(store: Any) -> dict[str, Any]:
    """Write ``results.csv`` and ``results.parquet`` of ``store`` (see the module docstring).

    Returns
    -------
    dict
        ``csv``, ``parquet`` (paths) and ``counts`` (rows per status).
    """
    from campaigns.store import CSV_FILE, PARQUET_FILE  # noqa: PLC0415

    index = _Index(store)
    cols = index.columns
    kinds = {c: _kind(index.kinds[c]) for c in cols}

    def write_csv(f: Any) -> None:
        text = io.TextIOWrapper(f, encoding="utf-8", newline="")
        w = csv.DictWriter(text, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for batch in index.ordered():
            for r in batch:
                w.writerow({c: _csv_value(r.get(c)) for c in cols})
        text.flush()
        text.detach()

    out: dict[str, Any] = {"csv": Path(_atomic_stream(store, CSV_FILE, write_csv)) if store.location.local
                           else _atomic_stream(store, CSV_FILE, write_csv)}
    try:
        import pyarrow as pa  # noqa: PLC0415
        import pyarrow.parquet as pq  # noqa: PLC0415
    except ImportError:  # pragma: no cover
        logger.warning("pyarrow is not installed: no Parquet export")
        out["counts"] = index.counts
        return out

    def write_parquet(f: Any) -> None:
        schema = pa.schema([(c, _arrow_array([], kinds[c]).type) for c in cols])
        with pq.ParquetWriter(f, schema) as writer:
            wrote = False
            for batch in index.ordered():
                writer.write_table(pa.table({c: _arrow_array([r.get(c) for r in batch], kinds[c]) for c in cols},
                                            schema=schema))
                wrote = True
            if not wrote:
                writer.write_table(schema.empty_table())

    path = _atomic_stream(store, PARQUET_FILE, write_parquet)
    out["parquet"] = Path(path) if store.location.local else path
    out["counts"] = index.counts
    return out


# -- series ------------------------------------------------------------------------------------------
_DTYPES = {"u1": "bool", "i4": "int32", "i8": "int64", "u8": "uint64", "f4": "float32", "f8": "float64"}


def _series_runs(store: Any) -> list[dict[str, Any]]:
    rows = store.rows(columns=("run_id", "index", "status", "series_bytes"))
    return [r for r in rows if (r.get("series_bytes") or 0) > 0 or store.has_series(r["run_id"])]


def _schema(store: Any, runs: list[dict[str, Any]]) -> dict[str, str]:
    """Column -> numpy dtype name over every run's header (float64 where runs disagree)."""
    out: dict[str, str] = {}
    for r in runs:
        head = read_header(store.series_bytes(r["run_id"])[:65536])
        codecs = {d["name"]: d["codec"] for d in head["columns"]}
        for d in head["columns"]:
            code = codecs[d["as"]] if d["codec"] == "same" else d["codec"]
            dt = _DTYPES[code]
            out[d["name"]] = dt if out.get(d["name"], dt) == dt else "float64"
    return out


def _load(store: Any, run_id: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    time, cols, _ = decode(store.series_bytes(run_id))
    return time, cols


def export_series(store: Any, fmt: str, out: str | Path | None = None) -> Path:
    """Every stored series of the campaign in one file (see the module docstring).

    Parameters
    ----------
    store : ResultsStore
    fmt : str
        ``"parquet"``, ``"csv"`` or ``"netcdf"``.
    out : path, optional
        Output file (default: ``series.parquet`` / ``series.csv`` / ``series.nc`` in the store).

    Returns
    -------
    Path

    Raises
    ------
    CampaignError
        Unknown format, no stored series, or (NetCDF) more data than memory holds.
    """
    if fmt not in FORMATS:
        raise CampaignError(f"--format {fmt!r}: use one of {', '.join(FORMATS)}")
    runs = _series_runs(store)
    if not runs:
        raise CampaignError(f"{store.location} has no stored series to export (record = false / \"metrics-only\"?)")
    schema = _schema(store, runs)
    target = Path(out) if out is not None else None
    if target is None:
        if not store.location.local:
            raise CampaignError("a store URL needs --out FILE for the export")
        target = Path(store.location.path(_SERIES_FILES[fmt]))
    target.parent.mkdir(parents=True, exist_ok=True)
    from cosim.recording import atomic_write  # noqa: PLC0415

    if fmt == "parquet":
        atomic_write(target, lambda f: _write_parquet(f, store, runs, schema), binary=True)
    elif fmt == "csv":
        atomic_write(target, lambda f: _write_csv(f, store, runs, schema), binary=False)
    else:
        _check_netcdf_size(store, runs, schema)
        buf = _KeepOpen()
        _write_netcdf(buf, store, runs, schema)            # scipy closes its file when done
        atomic_write(target, lambda f: f.write(buf.getvalue()), binary=True)
    logger.info("exported the series of %d runs to %s", len(runs), target)
    return target


def _write_parquet(f: Any, store: Any, runs: list[dict[str, Any]], schema: dict[str, str]) -> None:
    import pyarrow as pa  # noqa: PLC0415
    import pyarrow.parquet as pq  # noqa: PLC0415

    fields = [("run_id", pa.string()), ("index", pa.int64()), ("time", pa.float64())]
    fields += [(c, pa.from_numpy_dtype(np.dtype(d))) for c, d in schema.items()]
    pschema = pa.schema(fields)
    with pq.ParquetWriter(f, pschema, compression="zstd") as writer:
        parts: list[Any] = []
        rows = 0
        for r in runs:
            time, cols = _load(store, r["run_id"])
            data = {"run_id": pa.array([r["run_id"]] * len(time), pa.string()),
                    "index": pa.array(np.full(len(time), int(r.get("index", 0)), dtype=np.int64)),
                    "time": pa.array(time)}
            for c, d in schema.items():
                v = cols.get(c)
                data[c] = (pa.array(v.astype(d), type=pa.from_numpy_dtype(np.dtype(d))) if v is not None
                           else pa.nulls(len(time), type=pa.from_numpy_dtype(np.dtype(d))))
            parts.append(pa.table(data, schema=pschema))
            rows += len(time)
            if rows >= 500_000:
                writer.write_table(pa.concat_tables(parts))
                parts, rows = [], 0
        if parts:
            writer.write_table(pa.concat_tables(parts))


def _write_csv(f: Any, store: Any, runs: list[dict[str, Any]], schema: dict[str, str]) -> None:
    w = csv.writer(f, lineterminator="\n")
    w.writerow(["run_id", "index", "time", *schema])
    for r in runs:
        time, cols = _load(store, r["run_id"])
        values = [cols.get(c) for c in schema]
        for i, t in enumerate(time):
            w.writerow([r["run_id"], r.get("index", 0), repr(float(t)),
                        *("" if v is None else (repr(float(v[i])) if v.dtype.kind == "f" else int(v[i]))
                          for v in values)])


def _check_netcdf_size(store: Any, runs: list[dict[str, Any]], schema: dict[str, str]) -> None:
    from cosim.recording import available_memory  # noqa: PLC0415

    longest = max(int(read_header(store.series_bytes(r["run_id"])[:65536])["rows"]) for r in runs)
    need = len(runs) * longest * (len(schema) + 1) * 8
    avail = available_memory()
    if avail is not None and need > 0.5 * avail:
        raise CampaignError(f"the NetCDF export of {len(runs):,} runs x {longest:,} points x {len(schema)} columns "
                            f"needs ~{need / 2**30:.1f} GiB of memory ({avail / 2**30:.1f} GiB available); use "
                            "--format parquet (streamed)")


class _KeepOpen(io.BytesIO):
    """A buffer that survives ``close()`` (scipy's netcdf_file closes the file it wrote) and then
    reports itself closed (so that it is not written twice)."""

    done = False

    def close(self) -> None:  # noqa: D102
        self.done = True

    @property
    def closed(self) -> bool:  # noqa: D102
        return self.done


def _write_netcdf(f: Any, store: Any, runs: list[dict[str, Any]], schema: dict[str, str]) -> None:
    from scipy.io import netcdf_file  # noqa: PLC0415

    loaded = [_load(store, r["run_id"]) for r in runs]
    longest = max(len(t) for t, _ in loaded)
    same_time = all(len(t) == longest and np.array_equal(t, loaded[0][0]) for t, _ in loaded)
    nc = netcdf_file(f, "w", version=2)
    nc.title = "flexlink-cosim campaign series"
    nc.createDimension("run", len(runs))
    nc.createDimension("time", longest)
    nc.createDimension("id", 16)
    ids = nc.createVariable("run_id", "c", ("run", "id"))
    ids[:] = np.array([list(r["run_id"].ljust(16)[:16]) for r in runs], dtype="S1")
    idx = nc.createVariable("run_index", "i4", ("run",))
    idx[:] = np.array([int(r.get("index", 0)) for r in runs], dtype=np.int32)
    if same_time:
        tv = nc.createVariable("time", "d", ("time",))
        tv[:] = loaded[0][0]
    else:
        tv = nc.createVariable("time", "d", ("run", "time"))
        tv[:] = _padded([t for t, _ in loaded], longest, np.float64)
    tv.units = "s"
    for c, d in schema.items():
        kind = "f" if d == "float32" else "d" if d in ("float64", "int64", "uint64") else "i" if d == "int32" else "b"
        dtype = {"f": np.float32, "d": np.float64, "i": np.int32, "b": np.int8}[kind]
        var = nc.createVariable(c.replace("/", "_"), kind, ("run", "time"))
        fill = np.nan if kind in "fd" else -1
        var[:] = _padded([cols.get(c, np.full(len(t), fill)) for t, cols in loaded], longest, dtype, fill)
    by_id = {r["run_id"]: r for r in store.rows()}
    params = sorted({k for r in by_id.values() for k, v in r.items() if k.startswith("p.")
                     and isinstance(v, (int, float)) and not isinstance(v, bool)})
    for k in params:
        values = [by_id.get(r["run_id"], {}).get(k) for r in runs]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            var = nc.createVariable(k, "d", ("run",))
            var[:] = np.array(values, dtype=np.float64)
    nc.close()


def _padded(arrays: list[np.ndarray], n: int, dtype: Any, fill: Any = np.nan) -> np.ndarray:
    out = np.full((len(arrays), n), fill, dtype=dtype)
    for i, a in enumerate(arrays):
        out[i, :len(a)] = a
    return out


__all__ = ["FORMATS", "export_series", "export_tables"]
