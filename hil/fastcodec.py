"""The per-step codec: encoders and decoders generated from ``hil/flexlink.dbc``, a table CRC.

cantools is the reference for the message set (it parses the DBC and `tests/hil/test_fastcodec.py`
checks, for random in-range values of every message, that this module's frames are byte-identical
to ``cantools`` ``encode`` + the E2E CRC and decode to the same values), but its generic
``encode``/``decode`` cost 2-6 us per frame plus a dict per call. Here every message of the DBC gets
three small functions compiled once (`compile` of generated source, at codec construction):

* ``encode_into(buf, counter, *values)``: range check of each physical value exactly as cantools'
  ``strict`` check (DBC min/max widened by 1e-6 of the scale), the raw value by the same expression as
  cantools' conversion (``round((v - offset) / scale)``), all signals OR-ed into one integer written
  into the preallocated ``bytearray`` with one `struct.pack_into`, then the E2E CRC into byte 0;
* ``crc(data, counter)``: CRC-8/AUTOSAR (polynomial 0x2F, init and xor-out 0xFF) over bytes 1..n-1
  and the data ID of that counter, unrolled over a precomputed 256-entry table;
* ``decode_into(data, out)``: all signals from one ``int.from_bytes``, sign extension, every raw value
  against its DBC range, then the physical values into the preallocated list ``out`` (only when every
  signal is in range); returns -1, or the index of the first signal out of range.

Only the constructs our DBC uses are generated: little-endian (Intel) integer signals, no
multiplexing; `FastMessage` refuses anything else when it is built (a test loads the whole DBC).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from typing import Any

from hil.errors import ProtocolError

E2E_SIGNALS = ("CRC", "Counter")
CRC8_POLY = 0x2F


def _crc8_table(poly: int = CRC8_POLY) -> tuple[int, ...]:
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return tuple(table)


#: CRC-8/AUTOSAR byte table (polynomial 0x2F, not reflected): ``crc = TABLE[crc ^ byte]``.
CRC8_TABLE: tuple[int, ...] = _crc8_table()


def profile2_crc(data: bytes | bytearray | memoryview, data_id: int) -> int:
    """E2E profile 2 CRC of a frame: CRC-8/AUTOSAR over ``data[1:]`` followed by ``data_id``
    (the table form of ``cantools.autosar.end_to_end.compute_profile2_crc``)."""
    t = CRC8_TABLE
    c = 0xFF
    for b in bytes(data[1:]):
        c = t[c ^ b]
    return t[c ^ (data_id & 0xFF)] ^ 0xFF


def _pack_plan(length: int) -> tuple[str, list[tuple[int, int]]]:
    """struct format and (shift, mask) chunks writing a ``length``-byte little-endian integer."""
    fmt = "<"
    chunks: list[tuple[int, int]] = []
    pos = 0
    for size, code in ((8, "Q"), (4, "I"), (2, "H"), (1, "B")):
        while length - pos >= size:
            fmt += code
            chunks.append((8 * pos, (1 << (8 * size)) - 1))
            pos += size
    return fmt, chunks


def _in_choices(value: float, choices: frozenset) -> bool:
    try:
        return round(value) in choices
    except (ValueError, OverflowError, TypeError):
        return False


class _Sig:
    """What the generated code needs of one cantools signal."""

    def __init__(self, sig: Any, message_name: str) -> None:
        if sig.byte_order != "little_endian":
            raise ProtocolError(f"{message_name}.{sig.name}: the fast codec handles little-endian signals only")
        if sig.conversion.is_float:
            raise ProtocolError(f"{message_name}.{sig.name}: the fast codec handles integer signals only")
        if sig.multiplexer_ids or sig.is_multiplexer:
            raise ProtocolError(f"{message_name}.{sig.name}: the fast codec handles no multiplexing")
        self.name = sig.name
        self.start = int(sig.start)
        self.length = int(sig.length)
        self.signed = bool(sig.is_signed)
        self.mask = (1 << self.length) - 1
        conv = getattr(sig.conversion, "_conversion", sig.conversion)  # NamedSignalConversion wraps one
        self.kind = type(conv).__name__
        self.scale = conv.scale
        self.offset = conv.offset
        self.conversion = sig.conversion
        self.choices = frozenset(sig.conversion.choices or ())
        lo = sig.minimum if sig.minimum is not None else -math.inf
        hi = sig.maximum if sig.maximum is not None else math.inf
        self.phys_limits = (float(lo), float(hi))
        tol = abs(sig.conversion.scale) * 1e-6  # cantools' strict check
        self.enc_limits = (lo - tol, hi + tol)
        if self.signed:
            bits_lo, bits_hi = -(1 << (self.length - 1)), (1 << (self.length - 1)) - 1
        else:
            bits_lo, bits_hi = 0, self.mask
        # raw limits: the DBC limits in counts, tolerant to the rounding of the scale factor
        rlo = math.ceil((lo - sig.offset) / sig.scale - 1e-6) if math.isfinite(lo) else bits_lo
        rhi = math.floor((hi - sig.offset) / sig.scale + 1e-6) if math.isfinite(hi) else bits_hi
        self.raw_limits = (max(int(rlo), bits_lo), min(int(rhi), bits_hi))
        if int(rlo) < bits_lo or int(rhi) > bits_hi:
            raise ProtocolError(f"{message_name}.{self.name}: DBC range [{lo}, {hi}] does not fit in "
                                f"{self.length} bits")
        self.is_int = self.kind == "IdentityConversion"

    def to_raw_expr(self, v: str, env: dict[str, Any], i: int) -> str:
        """Python expression of the raw value, the same arithmetic as cantools' conversion."""
        if self.kind == "IdentityConversion":
            return f"round({v})"
        if self.kind == "LinearConversion":
            return f"round(({v} - {self.offset!r}) / {self.scale!r})"
        env[f"_conv{i}"] = self.conversion.numeric_scaled_to_raw  # anything else: cantools' own
        return f"_conv{i}({v})"

    def to_phys_expr(self, r: str) -> str:
        if self.kind == "IdentityConversion":
            return r
        return f"{r} * {self.scale!r} + {self.offset!r}"


class FastMessage:
    """Generated codec of one DBC message (see the module docstring).

    Parameters
    ----------
    message : cantools Message
    data_ids : sequence of 16 int
        E2E profile 2 data ID of each alive-counter value.

    Attributes
    ----------
    signals : tuple of str
        The message's signals without ``CRC`` and ``Counter``, in DBC order: the positional order of
        ``encode_into`` values and of ``decode_into``'s ``out``.
    """

    def __init__(self, message: Any, data_ids: Sequence[int]) -> None:
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.is_fd: bool = bool(message.is_fd)
        self.data_ids = tuple(int(d) & 0xFF for d in data_ids)
        if len(self.data_ids) != 16:
            raise ProtocolError(f"{self.name}: 16 data IDs expected")
        names = [s.name for s in message.signals]
        if names[:2] != list(E2E_SIGNALS):
            raise ProtocolError(f"{self.name}: the first signals must be CRC and Counter (E2E profile 2)")
        crc_sig, ctr_sig = message.signals[0], message.signals[1]
        if (crc_sig.start, crc_sig.length, ctr_sig.start, ctr_sig.length) != (0, 8, 8, 4):
            raise ProtocolError(f"{self.name}: CRC must be bits 0-7 and Counter bits 8-11")
        self.sigs = [_Sig(s, self.name) for s in message.signals[2:]]
        self.signals: tuple[str, ...] = tuple(s.name for s in self.sigs)
        self.index = {n: i for i, n in enumerate(self.signals)}
        self.raw_limits = [s.raw_limits for s in self.sigs]
        self.phys_limits = [s.phys_limits for s in self.sigs]
        self.encode_into: Callable[..., None]
        self.crc: Callable[[Any, int], int]
        self.decode_into: Callable[[Any, list], int]
        self.decode_raw: Callable[[Any], tuple]
        self._build()

    # -- code generation ------------------------------------------------------------------------
    def _build(self) -> None:
        n = self.length
        env: dict[str, Any] = {"T": CRC8_TABLE, "D": self.data_ids, "_bad": self._range_error,
                               "_from_bytes": int.from_bytes, "_in_choices": _in_choices}
        fmt, chunks = _pack_plan(n)
        env["_pack_into"] = struct.Struct(fmt).pack_into
        args = ", ".join(f"v{i}" for i in range(len(self.sigs)))
        crc_lines = ["    c = T[255 ^ b[1]]"] + [f"    c = T[c ^ b[{j}]]" for j in range(2, n)]
        src = [f"def encode_into(b, counter{', ' if args else ''}{args}):"]
        for i, s in enumerate(self.sigs):
            lo, hi = s.enc_limits
            if s.choices:
                # cantools skips the range check of a value whose raw value is one of the choices
                env[f"_choices{i}"] = s.choices
                src.append(f"    if not ({lo!r} <= v{i} <= {hi!r}) and not _in_choices(v{i}, _choices{i}): "
                           f"raise _bad({i}, v{i})")
            else:
                src.append(f"    if not ({lo!r} <= v{i} <= {hi!r}): raise _bad({i}, v{i})")
        terms = ["((counter & 15) << 8)"]
        for i, s in enumerate(self.sigs):
            terms.append(f"(({s.to_raw_expr(f'v{i}', env, i)} & {s.mask}) << {s.start})")
        src.append("    x = " + " | ".join(terms))
        parts = ", ".join(f"(x >> {sh}) & {m}" if sh else f"x & {m}" for sh, m in chunks)
        src.append(f"    _pack_into(b, 0, {parts})")
        src += crc_lines
        src.append("    b[0] = T[c ^ D[counter & 15]] ^ 255")
        src.append("")
        src.append("def crc(b, counter):")
        src += crc_lines
        src.append("    return T[c ^ D[counter & 15]] ^ 255")
        src.append("")
        src.append("def decode_raw(b):")
        src.append("    x = _from_bytes(b, 'little')")
        self._raw_lines(src)
        src.append(f"    return ({''.join(f'r{i}, ' for i in range(len(self.sigs)))})")
        src.append("")
        src.append("def decode_into(b, out):")
        src.append("    x = _from_bytes(b, 'little')")
        self._raw_lines(src)
        for i, s in enumerate(self.sigs):
            lo, hi = s.raw_limits
            src.append(f"    if r{i} < {lo} or r{i} > {hi}: return {i}")
        for i, s in enumerate(self.sigs):
            src.append(f"    out[{i}] = {s.to_phys_expr(f'r{i}')}")
        src.append("    return -1")
        code = compile("\n".join(src) + "\n", f"<fastcodec {self.name}>", "exec")
        exec(code, env)  # noqa: S102 - our own generated source, from the DBC's numbers only
        self.encode_into = env["encode_into"]
        self.crc = env["crc"]
        self.decode_raw = env["decode_raw"]
        self.decode_into = env["decode_into"]
        self.source = "\n".join(src)

    def _raw_lines(self, src: list[str]) -> None:
        for i, s in enumerate(self.sigs):
            src.append(f"    r{i} = (x >> {s.start}) & {s.mask}" if s.start else f"    r{i} = x & {s.mask}")
            if s.signed:
                src.append(f"    if r{i} & {1 << (s.length - 1)}: r{i} -= {1 << s.length}")

    def _range_error(self, i: int, value: float) -> ProtocolError:
        lo, hi = self.phys_limits[i]
        return ProtocolError(f"cannot encode {self.name}: {self.signals[i]} = {value!r} outside its DBC range "
                             f"[{lo:.6g}, {hi:.6g}]")

    def scaled(self, i: int, raw: int) -> float:
        """Physical value of raw value ``raw`` of signal ``i``."""
        s = self.sigs[i]
        return raw if s.is_int else raw * s.scale + s.offset
