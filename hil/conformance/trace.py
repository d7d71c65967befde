"""What the conformance kit saw: every frame of a scenario, decoded leniently, and its printed form.

The kit judges a device under test (DUT) rule by rule, so one defect must not hide the others: a
frame with a wrong CRC is still read for its counter, its step number and its ranges. `Lenient`
decodes any frame of the DBC that way (`Seen`: length, CRC, counter, raw and physical values,
the signals out of range, bits set outside every signal); `Trace` keeps the frames of one scenario
in arrival order, both directions (the DUT's and the kit's own), with the kit's clock and the bus
timestamp, and `Trace.dump` / `Seen.line` print them for a report ("the frames that broke it").
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import can

from hil.dbc import default_database, fast_messages
from hil.protocol import STATE_NAMES, FAULT_NAMES

logger = logging.getLogger(__name__)


@dataclass
class Seen:
    """One frame as the kit saw it.

    Attributes
    ----------
    t : float
        Kit clock (``time.monotonic``) at reception or sending [s].
    stamp : float
        Bus timestamp of the frame (python-can ``timestamp``; the kit clock when it has none) [s].
    sent : bool
        True for the kit's own frames.
    name : str
        DBC message name (``"0x..."`` for an id not in the DBC).
    data : bytes
    length_ok, crc_ok : bool
    counter : int
        Alive counter (low nibble of byte 1).
    values : dict
        Physical values of every signal (read even when the CRC or a range is wrong).
    out_of_range : list of str
        Signals whose raw value is outside its DBC range.
    stray_bits : int
        Bits set outside every signal (must be 0).
    crc_expected : int
        The CRC the contract gives for this payload.
    """

    t: float
    stamp: float
    sent: bool
    name: str
    data: bytes
    frame_id: int
    length_ok: bool = True
    crc_ok: bool = True
    counter: int = 0
    values: dict[str, float] = field(default_factory=dict)
    out_of_range: list[str] = field(default_factory=list)
    stray_bits: int = 0
    crc_expected: int = 0
    index: int = 0

    def get(self, signal: str, default: float = -1.0) -> float:
        """Value of ``signal`` (``default`` when the frame has no such signal)."""
        return self.values.get(signal, default)

    def line(self, t0: float = 0.0) -> str:
        """One line for a report: time, direction, name, id, payload, counter, the decoded values."""
        who = "kit" if self.sent else "DUT"
        payload = self.data.hex(" ")
        extra = []
        if not self.length_ok:
            extra.append(f"{len(self.data)} bytes")
        if self.length_ok and not self.crc_ok:
            extra.append(f"CRC 0x{self.data[0]:02x}, expected 0x{self.crc_expected:02x}")
        if self.out_of_range:
            extra.append("out of range: " + ", ".join(self.out_of_range))
        if self.stray_bits:
            extra.append(f"bits outside the signals: 0x{self.stray_bits:x}")
        shown = []
        for k, v in self.values.items():
            if k == "State":
                shown.append(f"State={STATE_NAMES.get(int(v), v)}")
            elif k == "Code":
                shown.append(f"Code={FAULT_NAMES.get(int(v), v)}")
            elif float(v).is_integer():
                shown.append(f"{k}={int(v)}")
            else:
                shown.append(f"{k}={v:.6g}")
        note = f" [{'; '.join(extra)}]" if extra else ""
        return (f"#{self.index} t=+{self.t - t0:.4f} s {who} {self.name} 0x{self.frame_id:03x} [{payload}] "
                f"counter {self.counter} {' '.join(shown)}{note}")


class Lenient:
    """Decode any frame of the DBC without rejecting it (see the module docstring)."""

    def __init__(self) -> None:
        self.db = default_database()
        self.fast = fast_messages(self.db)
        self.by_id = {f.frame_id: f for f in self.fast.values()}
        self.used: dict[int, int] = {}
        for m in self.db.messages:
            mask = 0
            for s in m.signals:
                mask |= ((1 << s.length) - 1) << s.start
            self.used[m.frame_id] = mask

    def decode(self, msg: can.Message, sent: bool, t: float | None = None) -> Seen:
        """A `Seen` for ``msg``."""
        now = time.monotonic() if t is None else t
        stamp = float(msg.timestamp or 0.0) or now
        data = bytes(msg.data)
        fast = self.by_id.get(msg.arbitration_id)
        if fast is None or msg.is_extended_id:
            return Seen(now, stamp, sent, f"0x{msg.arbitration_id:x}", data, msg.arbitration_id, length_ok=False)
        seen = Seen(now, stamp, sent, fast.name, data, fast.frame_id)
        seen.length_ok = len(data) == fast.length
        padded = (data + bytes(fast.length))[:fast.length]
        seen.counter = padded[1] & 0x0F if len(padded) > 1 else 0
        seen.crc_expected = fast.crc(padded, seen.counter)
        seen.crc_ok = seen.length_ok and seen.crc_expected == padded[0]
        raw = fast.decode_raw(padded)
        for i, (r, (lo, hi)) in enumerate(zip(raw, fast.raw_limits)):
            seen.values[fast.signals[i]] = fast.scaled(i, r)
            if r < lo or r > hi:
                seen.out_of_range.append(f"{fast.signals[i]} = {fast.scaled(i, r):.6g}")
        seen.stray_bits = int.from_bytes(padded, "little") & ~self.used[fast.frame_id]
        return seen


class Trace:
    """The frames of one scenario (both directions), in order.

    Parameters
    ----------
    scenario : str
    """

    def __init__(self, scenario: str) -> None:
        self.scenario = scenario
        self.frames: list[Seen] = []
        self.t0 = time.monotonic()
        self.notes: list[str] = []
        self.dut_started_by_kit = False
        self.marks: dict[str, float] = {}

    def add(self, seen: Seen) -> Seen:
        """Append ``seen`` (numbered in arrival order)."""
        seen.index = len(self.frames)
        self.frames.append(seen)
        return seen

    def mark(self, name: str, t: float | None = None) -> None:
        """Remember when the kit did something (``stopped_answering``, ``fault_sent`` ...)."""
        self.marks[name] = time.monotonic() if t is None else t

    def dut(self, name: str | None = None) -> list[Seen]:
        """Frames of the DUT (of message ``name`` only when given)."""
        return [f for f in self.frames if not f.sent and (name is None or f.name == name)]

    def lines(self, frames: list[Seen], limit: int = 12) -> list[str]:
        """Printed ``frames`` (at most ``limit``, then how many more)."""
        out = [f.line(self.t0) for f in frames[:limit]]
        if len(frames) > limit:
            out.append(f"... and {len(frames) - limit} more")
        return out

    def around(self, seen: Seen, before: int = 3, after: int = 3) -> list[Seen]:
        """``seen`` with the frames just before and after it."""
        i = seen.index
        return self.frames[max(0, i - before): i + after + 1]


def describe(value: Any) -> str:
    """A short printable form of a signal value."""
    return str(int(value)) if float(value).is_integer() else f"{value:.6g}"
