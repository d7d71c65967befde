"""Compact per-run time series: what a campaign records (``record = ...``) and how it is stored.

Record modes (``[campaign] record``, `RecordMode.parse`):

``true`` / ``"compact"`` (default)
    every recorded column, every k-th communication point with the smallest k that keeps a run at
    `MAX_POINTS` points or fewer (k = 1 up to 4 s at Ts = 2 ms; the robustness map's 10 s runs: k = 3);
``"all"``
    every column at every communication point;
``"decimated:N"``
    every column at every N-th point;
``["plant.phi1", ...]``
    these columns (the time axis always) at every point;
``false`` / ``"metrics-only"``
    nothing: the row (metrics, verdicts) only.

The metrics of a row are computed in the worker from the full-precision, full-rate data *before*
anything is stored (`campaigns.run_one`), so the record mode never changes a metric.

Encoding (`encode` / `decode`), one file per run: ``b"FLXS"``, a 4-byte little-endian header length,
the zlib-compressed JSON header (columns, their codecs, the run's metadata), then one
zlib-compressed payload of every column's block. Per column:

* ``u1``: only 0 and 1 (saturation flags, booleans) -- exact;
* ``i4``: integral values within int32 (counters, enumerations) -- exact, delta-coded;
* ``i8`` / ``u8``: the master's exact 64-bit integer columns -- exact;
* ``f4``: float32 where its precision allows (the float32 spacing at the column's largest magnitude
  is at most 1e-4 of the column's range), its bit patterns delta-coded (order 0, 1 or 2, whichever
  is smallest) and byte-shuffled -- smooth signals then compress to a few bits per point;
* ``f8``: float64, exact (columns whose range float32 cannot resolve, and constants);
* ``same``: identical to an earlier column (stored once).

The time axis is stored as ``t0 + i dt`` when it is exactly that, else as float64 (exact).
"""

from __future__ import annotations

import json
import math
import struct
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from campaigns.errors import CampaignSpecError, ResultsStoreError

MAGIC = b"FLXS"
VERSION = 1
#: Points per run kept by the default (``compact``) mode.
MAX_POINTS = 2000
#: File name suffix of a run's series in ``OUT/runs/``.
SUFFIX = ".flxs"
_F4_RESOLUTION = 1e-4


@dataclass(frozen=True)
class RecordMode:
    """What a campaign stores of each run's series (see the module docstring).

    Attributes
    ----------
    kind : str
        ``"compact"``, ``"all"``, ``"decimated"``, ``"columns"`` or ``"metrics-only"``.
    every : int
        Decimation factor of ``"decimated"`` (1 otherwise; ``"compact"`` chooses its own).
    columns : tuple of str
        The columns of ``"columns"``.
    """

    kind: str = "compact"
    every: int = 1
    columns: tuple[str, ...] = ()

    @classmethod
    def parse(cls, value: Any, where: str = "[campaign] record") -> "RecordMode":
        """The mode of a ``record`` value (bool, string or list of column names).

        Raises
        ------
        CampaignSpecError
            Naming the value and the allowed forms.
        """
        allowed = ('true (compact), false or "metrics-only", "compact", "all", "decimated:N" (N >= 1) or a list '
                   'of column names such as ["plant.phi1", "law.u_hat1"]')
        if value is True:
            return cls("compact")
        if value is False:
            return cls("metrics-only")
        if isinstance(value, str):
            if value in ("compact", "all", "metrics-only"):
                return cls(value)
            if value.startswith("decimated:"):
                n = value.partition(":")[2]
                if n.isdigit() and int(n) >= 1:
                    return cls("decimated", every=int(n))
            raise CampaignSpecError(f"{where} = {value!r} is not a record mode; use {allowed}")
        if isinstance(value, list) and value and all(isinstance(c, str) and "." in c for c in value):
            if len(set(value)) != len(value):
                raise CampaignSpecError(f"{where} lists a column twice: {value!r}")
            return cls("columns", columns=tuple(value))
        raise CampaignSpecError(f"{where} = {value!r} is not a record mode; use {allowed}")

    @property
    def stores(self) -> bool:
        """Whether any series is stored."""
        return self.kind != "metrics-only"

    def to_value(self) -> Any:
        """The TOML value of the mode (inverse of `parse`)."""
        if self.kind == "decimated":
            return f"decimated:{self.every}"
        if self.kind == "columns":
            return list(self.columns)
        return {"compact": True, "metrics-only": False}.get(self.kind, self.kind)

    def step(self, n_points: int) -> int:
        """The decimation factor for a run of ``n_points`` recorded points."""
        if self.kind == "decimated":
            return self.every
        if self.kind == "compact":
            return max(1, math.ceil((n_points - 1) / MAX_POINTS))
        return 1


def _shuffle(raw: bytes, size: int) -> bytes:
    return np.frombuffer(raw, np.uint8).reshape(-1, size).T.tobytes() if raw else b""


def _unshuffle(raw: bytes, size: int) -> bytes:
    return np.frombuffer(raw, np.uint8).reshape(size, -1).T.tobytes() if raw else b""


def _delta(u: np.ndarray, order: int) -> np.ndarray:
    d = u.copy()
    for _ in range(order):
        d[1:] = d[1:] - d[:-1].copy()      # wrapping integer arithmetic: exactly invertible
    return d


def _undelta(d: np.ndarray, order: int) -> np.ndarray:
    u = d.copy()
    for _ in range(order):
        u = np.cumsum(u, dtype=u.dtype)
    return u


def _best_delta(u: np.ndarray) -> tuple[int, np.ndarray]:
    best: tuple[float, int, np.ndarray] | None = None
    for order in (0, 1, 2):
        d = _delta(u, order)
        cost = float(np.abs(d.astype(np.int64)).sum())
        if best is None or cost < best[0]:
            best = (cost, order, d)
    assert best is not None
    return best[1], best[2]


def _f4_allowed(x: np.ndarray) -> bool:
    finite = x[np.isfinite(x)]
    if finite.size == 0:
        return True
    top = float(np.max(np.abs(finite)))
    span = float(np.max(finite) - np.min(finite))
    if top >= 3.0e38 or span == 0.0:
        return False
    return top * 2.0 ** -23 <= _F4_RESOLUTION * span


def _encode_column(x: np.ndarray) -> tuple[dict[str, Any], bytes]:
    """Codec description and block of one column (see the module docstring)."""
    if x.dtype.kind in "iu" and x.dtype.itemsize == 8:
        code = "i8" if x.dtype.kind == "i" else "u8"
        return {"codec": code}, _shuffle(np.ascontiguousarray(x).tobytes(), 8)
    x = np.asarray(x, dtype=np.float64)
    finite = np.isfinite(x).all()
    if finite and x.size and np.all((x == 0.0) | (x == 1.0)):
        return {"codec": "u1"}, x.astype(np.uint8).tobytes()
    if finite and x.size and np.all(x == np.round(x)) and np.abs(x).max() < 2**31 - 1:
        order, d = _best_delta(x.astype(np.int32))
        return {"codec": "i4", "order": order}, _shuffle(d.tobytes(), 4)
    if _f4_allowed(x):
        order, d = _best_delta(x.astype(np.float32).view(np.int32))
        return {"codec": "f4", "order": order}, _shuffle(d.tobytes(), 4)
    return {"codec": "f8"}, _shuffle(x.tobytes(), 8)


def _decode_column(desc: dict[str, Any], raw: bytes, n: int) -> np.ndarray:
    code = desc["codec"]
    if code == "u1":
        return np.frombuffer(raw, np.uint8).astype(np.float64)
    if code in ("i8", "u8"):
        return np.frombuffer(_unshuffle(raw, 8), np.int64 if code == "i8" else np.uint64).copy()
    if code == "f8":
        return np.frombuffer(_unshuffle(raw, 8), np.float64).copy()
    d = np.frombuffer(_unshuffle(raw, 4), np.int32).copy()
    u = _undelta(d, int(desc.get("order", 0)))
    return u.astype(np.float64) if code == "i4" else u.view(np.float32).astype(np.float64)


_BLOCK_BYTES = {"u1": 1, "i4": 4, "f4": 4, "f8": 8, "i8": 8, "u8": 8}


def encode(time: np.ndarray, columns: dict[str, np.ndarray], meta: dict[str, Any], every: int = 1) -> bytes:
    """The compact file of one run's series.

    Parameters
    ----------
    time : numpy.ndarray
        Communication points [s] of the rows (already decimated).
    columns : dict of str to numpy.ndarray
        Column name -> values at those points (float64, or the master's exact int64 / uint64).
    meta : dict
        The run's metadata (`cosim.recording.RunResult.metadata` plus the campaign parameters).
    every : int
        Decimation factor the rows were taken with (recorded in the header).

    Returns
    -------
    bytes
    """
    time = np.asarray(time, dtype=np.float64)
    n = int(time.size)
    head: dict[str, Any] = {"format": "flexlink-series", "version": VERSION, "rows": n, "every": int(every)}
    blocks: list[bytes] = []
    if n >= 2:
        t0, dt = float(time[0]), float(time[1] - time[0])
        uniform = np.array_equal(t0 + np.arange(n) * dt, time)
    else:
        t0, dt, uniform = (float(time[0]) if n else 0.0), 0.0, True
    if uniform:
        head["time"] = {"t0": t0, "dt": dt}
    else:
        head["time"] = {"codec": "f8"}
        blocks.append(_shuffle(time.tobytes(), 8))
    descs = []
    seen: dict[bytes, str] = {}
    for name, values in columns.items():
        arr = np.ascontiguousarray(values)
        key = arr.dtype.str.encode() + arr.tobytes()
        if key in seen:
            descs.append({"name": name, "codec": "same", "as": seen[key]})
            continue
        seen[key] = name
        desc, block = _encode_column(arr)
        descs.append({"name": name, **desc})
        blocks.append(block)
    head["columns"] = descs
    head["meta"] = meta
    header = zlib.compress(json.dumps(head, default=_json_default, allow_nan=True).encode(), 6)
    return MAGIC + struct.pack("<I", len(header)) + header + zlib.compress(b"".join(blocks), 6)


def read_header(data: bytes) -> dict[str, Any]:
    """The header of a file written by `encode` (``data`` may be just its first bytes)."""
    if data[:4] != MAGIC or len(data) < 8:
        raise ResultsStoreError("not a flexlink series file (bad magic)")
    (length,) = struct.unpack("<I", data[4:8])
    try:
        return json.loads(zlib.decompress(data[8:8 + length]))
    except (zlib.error, ValueError) as exc:
        raise ResultsStoreError(f"corrupt series header ({exc})") from exc


def decode(data: bytes) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, Any]]:
    """``(time, columns, header)`` of a file written by `encode`.

    Raises
    ------
    ResultsStoreError
        The bytes are not a complete series file.
    """
    head = read_header(data)
    (length,) = struct.unpack("<I", data[4:8])
    try:
        payload = zlib.decompress(data[8 + length:])
    except zlib.error as exc:
        raise ResultsStoreError(f"corrupt series payload ({exc})") from exc
    n = int(head["rows"])
    pos = 0
    tspec = head["time"]
    if tspec.get("codec") == "f8":
        time = np.frombuffer(_unshuffle(payload[:8 * n], 8), np.float64).copy()
        pos = 8 * n
    else:
        time = tspec["t0"] + np.arange(n) * tspec["dt"]
    cols: dict[str, np.ndarray] = {}
    for desc in head["columns"]:
        if desc["codec"] == "same":
            cols[desc["name"]] = cols[desc["as"]]
            continue
        size = _BLOCK_BYTES[desc["codec"]] * n
        if pos + size > len(payload):
            raise ResultsStoreError(f"truncated series payload (column {desc['name']})")
        cols[desc["name"]] = _decode_column(desc, payload[pos:pos + size], n)
        pos += size
    return time, cols, head


def to_run_result(data: bytes) -> Any:
    """A `cosim.recording.RunResult` of a stored series (``result["plant.phi1"]``, ``.time`` ...)."""
    from cosim.recording import RunResult  # noqa: PLC0415

    time, cols, head = decode(data)
    names = list(cols)
    exact = {c: a for c, a in cols.items() if a.dtype.kind in "iu"}
    matrix = (np.column_stack([a.astype(np.float64) for a in cols.values()]) if names
              else np.empty((len(time), 0)))
    meta = dict(head.get("meta", {}))
    meta["every"] = head.get("every", 1)
    return RunResult(time, names, matrix, meta, bool(meta.get("complete", True)), exact,
                     dict(meta.get("column_types", {})), meta.get("termination"))


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)
