"""The flexlink CAN message set (``hil/flexlink.dbc``): E2E-protected encoding and checked decoding.

Every frame is 8 bytes and protected by AUTOSAR E2E profile 2: byte 0 is the CRC-8/AUTOSAR
(polynomial 0x2F) of bytes 1..7 followed by a data ID, the low nibble of byte 1 is a 4-bit alive
counter. Profile 2 takes the data ID from a 16-entry list indexed by the counter; ours is

    data_id(frame_id, counter) = (frame_id + 0x11 * counter) mod 256

(documented in ``docs/can_protocol.md`` for firmware writers). The CRC is computed with
`cantools.autosar.end_to_end.compute_profile2_crc`; counter tracking is `hil.e2e_monitor`.

`FrameCodec.decode` checks, in this order, and rejects (raises `FrameRejected`, counted in
`FrameCodec.counts`): the length (cantools accepts long frames), the CRC, the cantools decoding,
every signal's raw value against its DBC range (cantools does not check ranges), the alive counter.
Only then are the values scaled. `FrameCodec.encode` refuses values outside the DBC ranges.

Signal names of the control laws map onto the frames as follows (the 1-DOF robot uses channel 1
and sends 0 on channel 2):

=======================  ===========================
law signal               frame.signal
=======================  ===========================
``theta1``, ``theta_m``  ``FLX_Angles.Theta1``
``theta2``               ``FLX_Angles.Theta2``
``Gamma1``, ``Gamma_c``  ``FLX_Torques.Gamma1``
``Gamma2``               ``FLX_Torques.Gamma2``
``q1``, ``q``            ``FLX_Command.Q1``
``q2``                   ``FLX_Command.Q2``
=======================  ===========================
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import can
import cantools
from cantools.autosar.end_to_end import compute_profile2_crc

from hil.e2e_monitor import CounterMonitor, RejectCounts
from hil.errors import FrameRejected, ProtocolError

logger = logging.getLogger(__name__)

DBC_PATH = Path(__file__).with_name("flexlink.dbc")
FRAME_LENGTH = 8

# message names
RIG_FAULT = "FLX_RigFault"
CTRL_FAULT = "FLX_CtrlFault"
SYNC = "FLX_Sync"
ANGLES = "FLX_Angles"
TORQUES = "FLX_Torques"
COMMAND = "FLX_Command"
RIG_HEARTBEAT = "FLX_RigHeartbeat"
CTRL_HEARTBEAT = "FLX_CtrlHeartbeat"

#: Heartbeat ``State`` values.
STATES: dict[str, int] = {"INIT": 0, "READY": 1, "RUNNING": 2, "SAFE_STOP": 3, "FAULT": 4, "FINISHED": 5}
STATE_NAMES: dict[int, str] = {v: k for k, v in STATES.items()}
#: Fault ``Code`` values.
FAULT_CODES: dict[str, int] = {
    "NONE": 0, "COMMAND_TIMEOUT": 1, "SENSOR_TIMEOUT": 2, "E2E_ERROR": 3, "OUT_OF_RANGE": 4,
    "PEER_FAULT": 5, "SAMPLE_TIME_MISMATCH": 6, "SHUTDOWN": 7, "INTERNAL": 8,
}
FAULT_NAMES: dict[int, str] = {v: k for k, v in FAULT_CODES.items()}
#: Sync ``Mode`` values.
MODES: dict[str, int] = {"lockstep": 0, "realtime": 1}

HEARTBEAT_PERIOD = 0.1
"""Heartbeat period of both nodes [s]."""

MEASURED_SIGNALS: dict[str, tuple[str, str]] = {
    "theta1": (ANGLES, "Theta1"), "theta_m": (ANGLES, "Theta1"), "theta2": (ANGLES, "Theta2"),
    "Gamma1": (TORQUES, "Gamma1"), "Gamma_c": (TORQUES, "Gamma1"), "Gamma2": (TORQUES, "Gamma2"),
}
COMMAND_SIGNALS: dict[str, str] = {"q1": "Q1", "q": "Q1", "q2": "Q2"}


def data_id(frame_id: int, counter: int) -> int:
    """Profile 2 data ID of ``frame_id`` for alive counter ``counter`` (see the module docstring)."""
    return (frame_id + 0x11 * counter) & 0xFF


def load_database(path: str | Path = DBC_PATH) -> cantools.database.can.Database:
    """Load the DBC strictly (overlapping signals, bad lengths raise `ProtocolError`)."""
    try:
        return cantools.database.load_file(str(path), strict=True)
    except (OSError, cantools.database.UnsupportedDatabaseFormatError) as exc:
        raise ProtocolError(f"cannot load the CAN database {path}: {exc}") from exc


@dataclass(frozen=True)
class Frame:
    """A decoded, checked frame.

    Attributes
    ----------
    name : str
        DBC message name.
    values : dict
        Physical signal values (CRC and Counter included, as integers).
    counter : int
        Alive counter.
    timestamp : float
        Receive time [s] (the python-can message timestamp, or the caller's ``now``).
    status : str
        Counter status, ``"ok"`` or ``"jump"``.
    """

    name: str
    values: dict[str, float]
    counter: int
    timestamp: float
    status: str


class _MessageSpec:
    """Pre-computed per-message data for the hot path."""

    def __init__(self, message: cantools.database.can.message.Message) -> None:
        self.message = message
        self.name = message.name
        self.frame_id = message.frame_id
        self.scales: list[tuple[str, float, float, bool]] = []
        self.raw_limits: dict[str, tuple[int, int]] = {}
        self.phys_limits: dict[str, tuple[float, float]] = {}
        for sig in message.signals:
            is_int = sig.scale == 1 and sig.offset == 0
            self.scales.append((sig.name, float(sig.scale), float(sig.offset), is_int))
            lo = sig.minimum if sig.minimum is not None else -math.inf
            hi = sig.maximum if sig.maximum is not None else math.inf
            self.phys_limits[sig.name] = (float(lo), float(hi))
            # raw limits: the DBC limits in counts, tolerant to the rounding of the scale factor
            rlo = math.ceil((lo - sig.offset) / sig.scale - 1e-6) if math.isfinite(lo) else -(1 << 63)
            rhi = math.floor((hi - sig.offset) / sig.scale + 1e-6) if math.isfinite(hi) else 1 << 63
            self.raw_limits[sig.name] = (int(rlo), int(rhi))


class FrameCodec:
    """Encode frames with alive counter + CRC; decode and check received ones.

    One codec per node: it keeps the transmit counters of the messages this node sends and the
    receive tracking (`CounterMonitor`) of the messages it receives.

    Parameters
    ----------
    database : cantools Database, optional
        Default: ``hil/flexlink.dbc``.
    max_lost : int
        Frames that may be lost between two accepted ones (see `CounterMonitor`).
    node : str, optional
        ``"Rig"`` or ``"Controller"``: `decode` then ignores (returns None, uncounted) the frames
        this node sends itself -- on a shared bus it sees them from other senders only as noise.
        Default: decode every message of the DBC.
    """

    def __init__(self, database: cantools.database.can.Database | None = None, max_lost: int = 1,
                 node: str | None = None) -> None:
        self.db = database if database is not None else load_database()
        if node is not None and node not in {n.name for n in self.db.nodes}:
            raise ProtocolError(f"node {node!r} is not in the DBC ({', '.join(n.name for n in self.db.nodes)})")
        self.counts = RejectCounts()
        self.monitor = CounterMonitor(max_lost=max_lost, counts=self.counts)
        self._by_name = {m.name: _MessageSpec(m) for m in self.db.messages}
        self._by_id = {s.frame_id: s for s in self._by_name.values()
                       if node is None or node not in s.message.senders}
        self._tx_counter: dict[str, int] = {name: 0 for name in self._by_name}

    # -- sending --------------------------------------------------------------------------------
    def spec(self, name: str) -> _MessageSpec:
        """The message ``name`` (raises `ProtocolError` naming the known ones)."""
        try:
            return self._by_name[name]
        except KeyError:
            raise ProtocolError(f"no message {name!r} in the DBC; known: {', '.join(self._by_name)}") from None

    def limits(self, name: str, signal: str) -> tuple[float, float]:
        """Physical DBC range ``(min, max)`` of ``name.signal``."""
        return self.spec(name).phys_limits[signal]

    def encode(self, name: str, values: Mapping[str, float]) -> can.Message:
        """Build message ``name`` from physical ``values`` (all signals but CRC and Counter).

        Raises
        ------
        ProtocolError
            Unknown message or signal, missing signal, value outside its DBC range.
        """
        spec = self.spec(name)
        counter = self._tx_counter[name]
        data = dict(values)
        data["CRC"] = 0
        data["Counter"] = counter
        try:
            payload = bytearray(spec.message.encode(data, scaling=True, padding=False, strict=True))
        except (cantools.database.EncodeError, KeyError, ValueError) as exc:
            raise ProtocolError(f"cannot encode {name} from {dict(values)}: {exc}") from exc
        payload[0] = compute_profile2_crc(bytes(payload), data_id(spec.frame_id, counter))  # type: ignore[arg-type]
        self._tx_counter[name] = (counter + 1) % 16
        return can.Message(arbitration_id=spec.frame_id, data=payload, is_extended_id=False)

    # -- receiving ------------------------------------------------------------------------------
    def known(self, arbitration_id: int) -> bool:
        """True when ``arbitration_id`` is a message of the DBC."""
        return arbitration_id in self._by_id

    def decode(self, message: can.Message, now: float | None = None) -> Frame | None:
        """Check and decode a received frame.

        Returns None for a frame that is not ours (unknown id, extended id, remote or error frame);
        such frames are ignored, not counted.

        Raises
        ------
        FrameRejected
            Wrong length, bad CRC, undecodable, a signal out of its DBC range, a repeated or
            out-of-sequence alive counter. The rejection is counted in `counts` first.
        """
        if message.is_extended_id or message.is_remote_frame or message.is_error_frame:
            return None
        spec = self._by_id.get(message.arbitration_id)
        if spec is None:
            return None
        data = bytes(message.data)
        name = spec.name
        if len(data) != FRAME_LENGTH:
            self._reject(name, "length", f"{name}: {len(data)} bytes, expected {FRAME_LENGTH}")
        counter = data[1] & 0x0F
        crc = compute_profile2_crc(data, data_id(spec.frame_id, counter))
        if crc != data[0]:
            self._reject(name, "crc", f"{name}: CRC 0x{data[0]:02x}, expected 0x{crc:02x} (counter {counter})")
        try:
            raw = spec.message.decode(data, decode_choices=False, scaling=False, allow_truncated=False,
                                      allow_excess=False)
        except cantools.database.DecodeError as exc:
            self._reject(name, "decode", f"{name}: cannot decode {data.hex()}: {exc}")
        for sig, (lo, hi) in spec.raw_limits.items():
            r = raw[sig]  # type: ignore[index]
            if r < lo or r > hi:
                plo, phi = spec.phys_limits[sig]
                self._reject(name, "range",
                             f"{name}.{sig} = {self._scale(spec, sig, r):.6g} outside its DBC range [{plo:.6g}, {phi:.6g}]")
        t = message.timestamp if now is None else now
        status = self.monitor.check(name, counter, t)
        if status in ("repeated", "sequence"):
            raise FrameRejected(f"{name}: alive counter {counter} {status}", name, status)
        values: dict[str, float] = {}
        for sig, scale, offset, is_int in spec.scales:
            r = raw[sig]  # type: ignore[index]
            values[sig] = int(r) if is_int else r * scale + offset
        return Frame(name, values, counter, t, status)

    @staticmethod
    def _scale(spec: _MessageSpec, sig: str, r: float) -> float:
        for n, scale, offset, _ in spec.scales:
            if n == sig:
                return r * scale + offset
        return float(r)

    def _reject(self, name: str, reason: str, message: str) -> None:
        self.counts.reject(name, reason)
        raise FrameRejected(message, name, reason)


def sensor_values(measured_names: Sequence[str], values: Sequence[float]) -> dict[str, dict[str, float]]:
    """Map law-named measured values onto ``{frame: {signal: value}}`` (absent channels 0)."""
    frames: dict[str, dict[str, float]] = {ANGLES: {"Theta1": 0.0, "Theta2": 0.0},
                                          TORQUES: {"Gamma1": 0.0, "Gamma2": 0.0}}
    for name, v in zip(measured_names, values):
        frame, sig = _measured(name)
        frames[frame][sig] = float(v)
    return frames


def _measured(name: str) -> tuple[str, str]:
    try:
        return MEASURED_SIGNALS[name]
    except KeyError:
        raise ProtocolError(
            f"measured signal {name!r} has no CAN frame; the protocol carries {', '.join(MEASURED_SIGNALS)}"
        ) from None


def measured_slots(measured_names: Iterable[str]) -> list[tuple[str, str]]:
    """``(frame, signal)`` of every measured name, in order."""
    return [_measured(n) for n in measured_names]


def command_slots(command_names: Iterable[str]) -> list[str]:
    """``FLX_Command`` signal of every command name, in order."""
    out = []
    for n in command_names:
        try:
            out.append(COMMAND_SIGNALS[n])
        except KeyError:
            raise ProtocolError(
                f"command {n!r} has no CAN signal; the protocol carries {', '.join(COMMAND_SIGNALS)}"
            ) from None
    return out
