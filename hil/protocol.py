"""The flexlink CAN message set (``hil/flexlink.dbc``, protocol version 2): layouts, E2E-protected
encoding and checked decoding.

Every frame is protected by AUTOSAR E2E profile 2: byte 0 is the CRC-8/AUTOSAR (polynomial 0x2F)
of bytes 1..n-1 followed by a data ID, the low nibble of byte 1 is a 4-bit alive counter. Profile 2
takes the data ID from a 16-entry list indexed by the counter; ours is

    data_id(frame_id, counter) = (frame_id + 0x11 * counter) mod 256

(documented in ``docs/can_protocol.md`` for firmware writers). Encoding and decoding use the codec
generated from the DBC (`hil.fastcodec`: table CRC, one integer per frame); cantools parses the DBC
and stays the reference the tests compare against. Counter tracking is `hil.e2e_monitor`.

Two per-step layouts (`StepLayout`), chosen by configuration (``--fd``), announced in both
heartbeats (``Layout``, with the protocol ``Version``):

=========  ==========  ==============================================  ==================
layout     robot       rig frames of one step (the last is its SYNC)   answer
=========  ==========  ==============================================  ==================
classic    2 channels  ``FLX_Angles``, ``FLX_Torques``                 ``FLX_Command``
classic    1 channel   ``FLX_Sensors1``                                ``FLX_Command``
fd         both        ``FLX_StepFD`` (20 bytes)                       ``FLX_CommandFD``
=========  ==========  ==============================================  ==================

The classic step frames carry the step number modulo 4096; ``FLX_Sync`` (the timebase: full step,
``Mode``, ``Period``) precedes step 0 and is repeated every 100 ms between two steps, and the receiver
extends the 12-bit step from it (`extend_step`). The FD step frame carries the full step, ``Mode``
and ``Period`` itself.

`FrameCodec.decode` checks, in this order, and rejects (raises `FrameRejected`, counted in
`FrameCodec.counts`): the length, the CRC, every signal's raw value against its DBC range, the alive
counter. Only then are the values scaled. `FrameCodec.encode` refuses values outside the DBC ranges.
The per-step paths of the rig and the controller use `FrameCodec.tx` (a `TxFrame`: one preallocated
``can.Message`` re-encoded in place) and `FrameCodec.decode_fast` (an `RxFrame` whose value list is
reused); `FrameCodec.encode` / `decode` build new objects and serve everything else.

Signal names of the control laws map onto the sensor vector (Theta1, Theta2, Gamma1, Gamma2) and
the commands as follows (the 1-DOF robot uses channel 1):

=======================  ==========  ==================================================
law signal               signal      frames
=======================  ==========  ==================================================
``theta1``, ``theta_m``  ``Theta1``  ``FLX_Angles``, ``FLX_Sensors1``, ``FLX_StepFD``
``theta2``               ``Theta2``  ``FLX_Angles``, ``FLX_StepFD``
``Gamma1``, ``Gamma_c``  ``Gamma1``  ``FLX_Torques``, ``FLX_Sensors1``, ``FLX_StepFD``
``Gamma2``               ``Gamma2``  ``FLX_Torques``, ``FLX_StepFD``
``q1``, ``q``            ``Q1``      ``FLX_Command``, ``FLX_CommandFD``
``q2``                   ``Q2``      ``FLX_Command``, ``FLX_CommandFD``
=======================  ==========  ==================================================
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import can
import cantools

from hil.dbc import DBC_PATH, attach_e2e, data_id, default_database, fast_messages, load_database
from hil.e2e_monitor import DEFAULT_SYNC_COUNTER, REJECTED, CounterMonitor, RejectCounts
from hil.errors import FrameRejected, ProtocolError
from hil.fastcodec import FastMessage

logger = logging.getLogger(__name__)

__all__ = ["DBC_PATH", "attach_e2e", "data_id", "default_database", "fast_messages", "load_database"]  # re-exported
PROTOCOL_VERSION = 2
"""Protocol version of this message set (the DBC's ``VERSION``, the heartbeats' ``Version``)."""
FRAME_LENGTH = 8
"""Data length of every classic frame (FD frames: their DBC length)."""

# message names
RIG_FAULT = "FLX_RigFault"
CTRL_FAULT = "FLX_CtrlFault"
SYNC = "FLX_Sync"
ANGLES = "FLX_Angles"
TORQUES = "FLX_Torques"
SENSORS1 = "FLX_Sensors1"
STEP_FD = "FLX_StepFD"
COMMAND = "FLX_Command"
COMMAND_FD = "FLX_CommandFD"
RIG_HEARTBEAT = "FLX_RigHeartbeat"
CTRL_HEARTBEAT = "FLX_CtrlHeartbeat"

#: Heartbeat ``State`` values.
STATES: dict[str, int] = {"INIT": 0, "READY": 1, "RUNNING": 2, "SAFE_STOP": 3, "FAULT": 4, "FINISHED": 5}
STATE_NAMES: dict[int, str] = {v: k for k, v in STATES.items()}
#: Fault ``Code`` values.
FAULT_CODES: dict[str, int] = {
    "NONE": 0, "COMMAND_TIMEOUT": 1, "SENSOR_TIMEOUT": 2, "E2E_ERROR": 3, "OUT_OF_RANGE": 4,
    "PEER_FAULT": 5, "SAMPLE_TIME_MISMATCH": 6, "SHUTDOWN": 7, "INTERNAL": 8, "PROTOCOL_MISMATCH": 9,
    "HEARTBEAT_TIMEOUT": 10,
}
FAULT_NAMES: dict[int, str] = {v: k for k, v in FAULT_CODES.items()}
#: Sync ``Mode`` values.
MODES: dict[str, int] = {"lockstep": 0, "realtime": 1}
#: Heartbeat ``Layout`` values.
LAYOUTS: dict[str, int] = {"classic": 0, "fd": 1}
LAYOUT_NAMES: dict[int, str] = {v: k for k, v in LAYOUTS.items()}

HEARTBEAT_PERIOD = 0.1
"""Heartbeat period of both nodes [s]; the classic timebase (``FLX_Sync``) is repeated as often."""
CLASSIC_STEP_MODULO = 4096
"""The classic step frames and ``FLX_Command`` carry the step number modulo this (12 bits)."""
FD_STEP_MODULO = 1 << 32

#: The sensor vector every layout fills: index 0..3.
SENSOR_SIGNALS: tuple[str, ...] = ("Theta1", "Theta2", "Gamma1", "Gamma2")
SENSOR_INDEX: dict[str, int] = {s: i for i, s in enumerate(SENSOR_SIGNALS)}
#: Law measured-signal name -> sensor signal.
MEASURED_SIGNALS: dict[str, str] = {
    "theta1": "Theta1", "theta_m": "Theta1", "theta2": "Theta2",
    "Gamma1": "Gamma1", "Gamma_c": "Gamma1", "Gamma2": "Gamma2",
}
#: Law command name -> command signal (both command frames).
COMMAND_SIGNALS: dict[str, str] = {"q1": "Q1", "q": "Q1", "q2": "Q2"}
COMMAND_INDEX: dict[str, int] = {"Q1": 0, "Q2": 1}


@dataclass(frozen=True)
class StepLayout:
    """What one step looks like on the bus in one layout.

    Attributes
    ----------
    name : str
        ``"classic"`` or ``"fd"``.
    channels : int
        1 or 2 (classic: the 1-DOF robot's single frame or the 2-DOF robot's two).
    rig_frames : tuple of str
        Rig frames of a step, in sending order; the last is the step frame (the step's SYNC).
    command : str
        The controller's answer.
    step_modulo : int
        The step frames and the command carry the step number modulo this.
    timebase : bool
        True when ``FLX_Sync`` carries the full step, ``Mode`` and ``Period`` (classic).
    """

    name: str
    channels: int
    rig_frames: tuple[str, ...]
    command: str
    step_modulo: int
    timebase: bool

    @property
    def step_frame(self) -> str:
        """The frame that completes a step (its SYNC)."""
        return self.rig_frames[-1]

    @property
    def frames_per_step(self) -> int:
        """Rig frames plus the command."""
        return len(self.rig_frames) + 1


_LAYOUTS: dict[tuple[str, int], StepLayout] = {
    ("classic", 2): StepLayout("classic", 2, (ANGLES, TORQUES), COMMAND, CLASSIC_STEP_MODULO, True),
    ("classic", 1): StepLayout("classic", 1, (SENSORS1,), COMMAND, CLASSIC_STEP_MODULO, True),
    ("fd", 2): StepLayout("fd", 2, (STEP_FD,), COMMAND_FD, FD_STEP_MODULO, False),
    ("fd", 1): StepLayout("fd", 1, (STEP_FD,), COMMAND_FD, FD_STEP_MODULO, False),
}
#: Step frames (SYNC of a step) -> (layout, channels).
STEP_FRAMES: dict[str, tuple[str, int]] = {TORQUES: ("classic", 2), SENSORS1: ("classic", 1), STEP_FD: ("fd", 2)}


def step_layout(layout: str = "classic", channels: int = 2) -> StepLayout:
    """The `StepLayout` of ``layout`` (``"classic"`` or ``"fd"``) for ``channels`` (1 or 2)."""
    try:
        return _LAYOUTS[(layout, int(channels))]
    except (KeyError, ValueError):
        raise ProtocolError(f"layout {layout!r} with {channels!r} channels: choose classic or fd, "
                            "1 or 2 channels") from None


def channels_of(names: Iterable[str]) -> int:
    """2 when any of ``names`` (law measured signals or commands) is on channel 2, else 1."""
    return 2 if any(MEASURED_SIGNALS.get(n, COMMAND_SIGNALS.get(n, "")).endswith("2") for n in names) else 1


def extend_step(expected: int, low: int, modulo: int = CLASSIC_STEP_MODULO) -> int | None:
    """The full step number whose residue is ``low``, at or after ``expected`` (the next step due).

    Returns None when ``low`` lies behind ``expected`` (more than half the modulo ahead: an old
    frame); a receiver keeps ``expected`` = last step served + 1, or the timebase's step.
    """
    d = (low - expected) % modulo
    if d >= modulo // 2:
        return None
    return expected + d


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


class TxFrame:
    """One message this node sends: a preallocated ``can.Message`` re-encoded in place per send.

    `encode` fills the message's ``bytearray`` (values positional, in `signals` order), advances the
    alive counter and returns the same ``can.Message`` object every time: send it before the next
    `encode` (python-can interfaces copy a frame in ``send``).
    """

    def __init__(self, fast: FastMessage) -> None:
        self.fast = fast
        self.name = fast.name
        self.signals = fast.signals
        self.counter = 0
        self.msg = can.Message(arbitration_id=fast.frame_id, data=bytearray(fast.length), is_extended_id=False,
                               is_fd=fast.is_fd, bitrate_switch=fast.is_fd)
        self.buf: bytearray = self.msg.data  # type: ignore[assignment]
        self._encode = fast.encode_into

    def encode(self, *values: float) -> can.Message:
        """Encode ``values`` with the next alive counter; raises `ProtocolError` (out of range,
        NaN), leaving the counter where it was."""
        c = self.counter
        self._encode(self.buf, c, *values)
        self.counter = (c + 1) & 15
        return self.msg

    def encode_mapping(self, values: Mapping[str, float]) -> can.Message:
        """`encode` from ``{signal: value}`` (every signal of the message but CRC and Counter)."""
        try:
            ordered = [values[s] for s in self.signals]
        except KeyError as exc:
            raise ProtocolError(f"cannot encode {self.name} from {dict(values)}: missing signal {exc}") from None
        extra = set(values) - set(self.signals) - {"CRC", "Counter"}
        if extra:
            raise ProtocolError(f"cannot encode {self.name}: no signal {', '.join(sorted(extra))} in it "
                                f"(signals: {', '.join(self.signals)})")
        try:
            return self.encode(*ordered)
        except (TypeError, ValueError, OverflowError) as exc:
            if isinstance(exc, ProtocolError):
                raise
            raise ProtocolError(f"cannot encode {self.name} from {dict(values)}: {exc}") from exc


class RxFrame:
    """Per-message receive state: the decoded values of the last accepted frame, reused.

    Attributes
    ----------
    name : str
    values : list of float
        Physical values in `signals` order of the last accepted frame (the next accepted frame of
        this id swaps in another list: read them before decoding the next frame).
    index : dict
        Signal name -> position in `values`.
    counter, status, time
        Of the last accepted frame.
    role : str
        ``"step"`` (a step frame, the step's SYNC), ``"sensors"`` (``FLX_Angles``), ``"timebase"``,
        ``"command"``, ``"heartbeat"``, ``"fault"``.
    layout, channels
        For step and sensor frames and commands: the layout it belongs to (else None).
    sensor_map : tuple of (int, int)
        ``(position in values, sensor index)`` of the sensor signals it carries.
    """

    def __init__(self, fast: FastMessage) -> None:
        self.fast = fast
        self.name = fast.name
        self.frame_id = fast.frame_id
        self.length = fast.length
        self.signals = fast.signals
        self.index = dict(fast.index)
        self.values: list[float] = [0.0] * len(fast.signals)
        self._scratch: list[float] = [0.0] * len(fast.signals)
        self.counter = 0
        self.status = "ok"
        self.time = 0.0
        self.crc = fast.crc
        self.decode_into = fast.decode_into
        self.sensor_map = tuple((i, SENSOR_INDEX[s]) for i, s in enumerate(fast.signals) if s in SENSOR_INDEX)
        self.layout: str | None = None
        self.channels = 0
        name = fast.name
        if name in STEP_FRAMES:
            self.role = "step"
            self.layout, self.channels = STEP_FRAMES[name]
        elif name == ANGLES:
            self.role, self.layout, self.channels = "sensors", "classic", 2
        elif name == SYNC:
            self.role, self.layout = "timebase", "classic"
        elif name in (COMMAND, COMMAND_FD):
            self.role, self.layout = "command", "classic" if name == COMMAND else "fd"
        elif name in (RIG_HEARTBEAT, CTRL_HEARTBEAT):
            self.role = "heartbeat"
        elif name in (RIG_FAULT, CTRL_FAULT):
            self.role = "fault"
        else:
            self.role = "other"

    def get(self, signal: str) -> float:
        """Value of ``signal`` in the last accepted frame."""
        return self.values[self.index[signal]]


class FrameCodec:
    """Encode frames with alive counter + CRC; decode and check received ones.

    One codec per node: it keeps the transmit counters of the messages this node sends and the
    receive tracking (`CounterMonitor`) of the messages it receives.

    Parameters
    ----------
    database : cantools Database, optional
        Default: ``hil/flexlink.dbc``.
    max_lost : int
        Frames that may be lost between two accepted ones (E2E profile 2 MaxDeltaCounterInit - 1,
        see `CounterMonitor`).
    sync_counter : int
        SyncCounterInit of the profile 2 receiver (see `CounterMonitor`).
    node : str, optional
        ``"Rig"`` or ``"Controller"``: `decode` then ignores (returns None, uncounted) the frames
        this node sends itself -- on a shared bus it sees them from other senders only as noise, and
        on a multicast bus it receives its own. Default: decode every message of the DBC.
    """

    def __init__(self, database: cantools.database.can.Database | None = None, max_lost: int = 1,
                 node: str | None = None, sync_counter: int = DEFAULT_SYNC_COUNTER) -> None:
        self.db = database if database is not None else default_database()
        if node is not None and node not in {n.name for n in self.db.nodes}:
            raise ProtocolError(f"node {node!r} is not in the DBC ({', '.join(n.name for n in self.db.nodes)})")
        self.counts = RejectCounts()
        self.monitor = CounterMonitor(max_lost=max_lost, counts=self.counts, sync_counter=sync_counter)
        self._fast = fast_messages(self.db)
        self._messages = {m.name: m for m in self.db.messages}
        self._tx: dict[str, TxFrame] = {name: TxFrame(f) for name, f in self._fast.items()}
        self._rx: dict[int, RxFrame] = {f.frame_id: RxFrame(f) for name, f in self._fast.items()
                                        if node is None or node not in self._messages[name].senders}
        self._check = self.monitor.check

    # -- sending --------------------------------------------------------------------------------
    def fast(self, name: str) -> FastMessage:
        """The generated codec of message ``name`` (raises `ProtocolError` naming the known ones)."""
        try:
            return self._fast[name]
        except KeyError:
            raise ProtocolError(f"no message {name!r} in the DBC; known: {', '.join(self._fast)}") from None

    def message(self, name: str) -> cantools.database.can.message.Message:
        """The cantools message ``name``."""
        self.fast(name)
        return self._messages[name]

    def limits(self, name: str, signal: str) -> tuple[float, float]:
        """Physical DBC range ``(min, max)`` of ``name.signal``."""
        f = self.fast(name)
        try:
            return f.phys_limits[f.index[signal]]
        except KeyError:
            raise ProtocolError(f"{name} has no signal {signal!r} ({', '.join(f.signals)})") from None

    def tx(self, name: str) -> TxFrame:
        """The reusable `TxFrame` of message ``name`` (shares its alive counter with `encode`)."""
        self.fast(name)
        return self._tx[name]

    def encode(self, name: str, values: Mapping[str, float]) -> can.Message:
        """Build a new message ``name`` from physical ``values`` (all signals but CRC and Counter).

        Raises
        ------
        ProtocolError
            Unknown message or signal, missing signal, value outside its DBC range.
        """
        tx = self.tx(name)
        msg = tx.encode_mapping(values)
        return can.Message(arbitration_id=msg.arbitration_id, data=bytearray(msg.data), is_extended_id=False,
                           is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch)

    # -- receiving ------------------------------------------------------------------------------
    def known(self, arbitration_id: int) -> bool:
        """True when ``arbitration_id`` is a message of the DBC this node receives."""
        return arbitration_id in self._rx

    def rx(self, name: str) -> RxFrame:
        """The `RxFrame` of message ``name`` (KeyError when this node does not receive it)."""
        self.fast(name)
        return self._rx[self._fast[name].frame_id]

    def decode_fast(self, message: can.Message, now: float) -> RxFrame | None:
        """Check and decode a received frame into its reused `RxFrame` (see `decode`).

        Returns None for a frame that is not ours (unknown id, extended id, remote or error frame, a
        message this node sends itself); such frames are ignored, not counted.

        Raises
        ------
        FrameRejected
            Wrong length, bad CRC, a signal out of its DBC range, a repeated or out-of-sequence alive
            counter. The rejection is counted in `counts` first; the `RxFrame` keeps its last
            accepted values.
        """
        rx = self._rx.get(message.arbitration_id)
        if rx is None or message.is_extended_id or message.is_remote_frame or message.is_error_frame:
            return None
        data = message.data
        if len(data) != rx.length:
            self._reject(rx.name, "length", f"{rx.name}: {len(data)} bytes, expected {rx.length}")
        counter = data[1] & 0x0F
        crc = rx.crc(data, counter)
        if crc != data[0]:
            self._reject(rx.name, "crc", f"{rx.name}: CRC 0x{data[0]:02x}, expected 0x{crc:02x} (counter {counter})")
        scratch = rx._scratch
        bad = rx.decode_into(data, scratch)
        if bad >= 0:
            raw = rx.fast.decode_raw(data)[bad]
            lo, hi = rx.fast.phys_limits[bad]
            self._reject(rx.name, "range", f"{rx.name}.{rx.signals[bad]} = {rx.fast.scaled(bad, raw):.6g} outside "
                                           f"its DBC range [{lo:.6g}, {hi:.6g}]")
        status = self._check(rx.name, counter, now)
        if status in REJECTED:
            raise FrameRejected(f"{rx.name}: alive counter {counter} {status}", rx.name, status)
        rx._scratch, rx.values = rx.values, scratch
        rx.counter = counter
        rx.status = status
        rx.time = now
        return rx

    def decode(self, message: can.Message, now: float | None = None) -> Frame | None:
        """Check and decode a received frame (a new `Frame`; `decode_fast` is the per-step form).

        Returns None for a frame that is not ours (unknown id, extended id, remote or error frame);
        such frames are ignored, not counted.

        Raises
        ------
        FrameRejected
            Wrong length, bad CRC, a signal out of its DBC range, a repeated or out-of-sequence alive
            counter. The rejection is counted in `counts` first.
        """
        t = message.timestamp if now is None else now
        got = self.decode_fast(message, t)
        if got is None:
            return None
        out: dict[str, float] = {"CRC": int(message.data[0]), "Counter": got.counter}
        out.update(zip(got.signals, got.values))
        return Frame(got.name, out, got.counter, t, got.status)

    def _reject(self, name: str, reason: str, message: str) -> None:
        self.counts.reject(name, reason)
        self.monitor.record(name, reason)
        raise FrameRejected(message, name, reason)


def sensor_values(measured_names: Sequence[str], values: Sequence[float]) -> dict[str, dict[str, float]]:
    """Map law-named measured values onto the classic 2-channel frames ``{frame: {signal: value}}``
    (absent channels 0)."""
    frames: dict[str, dict[str, float]] = {ANGLES: {"Theta1": 0.0, "Theta2": 0.0},
                                          TORQUES: {"Gamma1": 0.0, "Gamma2": 0.0}}
    for name, v in zip(measured_names, values):
        sig = _measured(name)
        frames[ANGLES if sig.startswith("Theta") else TORQUES][sig] = float(v)
    return frames


def _measured(name: str) -> str:
    try:
        return MEASURED_SIGNALS[name]
    except KeyError:
        raise ProtocolError(
            f"measured signal {name!r} has no CAN frame; the protocol carries {', '.join(MEASURED_SIGNALS)}"
        ) from None


def measured_index(measured_names: Iterable[str]) -> list[int]:
    """Sensor-vector index (`SENSOR_SIGNALS`) of every measured name, in order."""
    return [SENSOR_INDEX[_measured(n)] for n in measured_names]


def measured_slots(measured_names: Iterable[str]) -> list[tuple[str, str]]:
    """``(classic 2-channel frame, signal)`` of every measured name, in order."""
    return [(ANGLES if s.startswith("Theta") else TORQUES, s) for s in map(_measured, measured_names)]


def command_slots(command_names: Iterable[str]) -> list[str]:
    """Command signal (``Q1``/``Q2``) of every command name, in order."""
    out = []
    for n in command_names:
        try:
            out.append(COMMAND_SIGNALS[n])
        except KeyError:
            raise ProtocolError(
                f"command {n!r} has no CAN signal; the protocol carries {', '.join(COMMAND_SIGNALS)}"
            ) from None
    return out


def command_index(command_names: Iterable[str]) -> list[int]:
    """Index (0 = Q1, 1 = Q2) of every command name, in order."""
    return [COMMAND_INDEX[s] for s in command_slots(command_names)]


class StepAssembler:
    """Rebuilds the rig's steps from its accepted frames, in any layout (replay, bus listeners).

    Feed it every accepted `RxFrame` of the rig in order; `feed` returns the full step number when
    the frame is a step frame (the step's SYNC), None otherwise. `sensors` then holds the step's
    sensor vector (`SENSOR_SIGNALS`), `seen` which entries were ever received.
    """

    def __init__(self) -> None:
        self.sensors = [0.0] * len(SENSOR_SIGNALS)
        self.seen = [False] * len(SENSOR_SIGNALS)
        self.next_step: int | None = None
        self.period_us: int | None = None
        self.mode: int | None = None
        self.layout: str | None = None
        self.channels = 0

    def feed(self, frame: RxFrame) -> int | None:
        """Take one accepted rig frame (see the class docstring)."""
        role = frame.role
        if role == "timebase":
            self.period_us, self.mode = int(frame.get("Period")), int(frame.get("Mode"))
            self.next_step = int(frame.get("Step"))
            return None
        if role not in ("sensors", "step"):
            return None
        for pos, i in frame.sensor_map:
            self.sensors[i] = frame.values[pos]
            self.seen[i] = True
        if role == "sensors":
            return None
        if frame.layout == "fd":
            step = int(frame.get("Step"))
            self.period_us, self.mode = int(frame.get("Period")), int(frame.get("Mode"))
        else:
            if self.next_step is None:
                return None
            step = extend_step(self.next_step, int(frame.get("Step")))
            if step is None:
                return None
        self.next_step = step + 1
        self.layout, self.channels = frame.layout, frame.channels
        return step
