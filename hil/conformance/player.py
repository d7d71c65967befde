"""The kit's side of a scenario: a correct peer of the device under test, which can misbehave on purpose.

`Player` owns the kit's bus for one scenario: every frame it receives or sends goes into the
scenario's `Trace` (decoded leniently, so that a defect of the DUT never stops the kit from driving
the session on), it sends its own heartbeat every 100 ms (or stops on purpose), and it remembers the
DUT's state as its heartbeats show it. `hil.conformance.play_controller` (the kit as the controller,
against a rig) and `hil.conformance.play_rig` (the kit as the rig, against a controller) build the
scenarios on it.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import can

from hil.bus import LinkBus
from hil.conformance.trace import Lenient, Seen, Trace
from hil.errors import BusLost
from hil.protocol import HEARTBEAT_PERIOD, LAYOUTS, PROTOCOL_VERSION, STATE_NAMES, STATES, FrameCodec
from hil.timeouts import Timeout

logger = logging.getLogger(__name__)

FAULT_STEP = 20
"""Step at which the fault scenarios inject their fault."""
INJECT_STEPS = (10, 30, 50, 70, 90)
"""Steps at which the nominal scenario injects one bad frame each (16 frames apart or more: the
DUT's E2E state machine must not go INVALID on the kit's own injections)."""
NOMINAL_STEPS = 110
"""Steps of the kit's nominal session when the kit plays the rig."""
HOLD = 0.3
"""After the reaction under test, the kit listens this long more [s] (frames that must not come)."""
NO_ANSWER_WAIT = 0.1
"""Lock-step: after an injected bad frame, the kit waits this long for a reaction that must not
come before it sends the genuine frame [s]."""


@dataclass
class KitOptions:
    """What the kit assumes of the DUT and how long it waits.

    Attributes
    ----------
    wait : float
        Seconds to wait for the DUT's first heartbeat in each scenario.
    limit : float
        Longest a scenario may take once the DUT's heartbeat was seen [s].
    data_timeout : Timeout, optional
        The DUT's command timeout (rig) / sensor timeout (controller) when not the documented default.
    heartbeat_timeout : Timeout, optional
        The DUT's heartbeat timeout when not the documented default.
    mode : str
        When the kit plays the rig: ``"lockstep"`` or ``"realtime"``.
    sample_time : float
        When the kit plays the rig: Ts [s] (the DUT's law must have it).
    channels : int
        When the kit plays the rig: 1 or 2 (classic layout: ``FLX_Sensors1`` or ``FLX_Angles`` +
        ``FLX_Torques``).
    layout : str
        When the kit plays the rig: ``"classic"`` or ``"fd"`` (against a rig the kit takes the
        DUT's layout from its heartbeat).
    """

    wait: float = 30.0
    limit: float = 60.0
    data_timeout: Timeout | None = None
    heartbeat_timeout: Timeout | None = None
    mode: str = "lockstep"
    sample_time: float = 0.002
    channels: int = 2
    layout: str = "classic"


class Player:
    """The kit's bus, trace and heartbeat for one scenario (see the module docstring).

    Parameters
    ----------
    bus : LinkBus
    trace : Trace
    node : str
        The node the kit plays: ``"Controller"`` or ``"Rig"``.
    heartbeat : str
        The kit's heartbeat message name.
    """

    def __init__(self, bus: LinkBus, trace: Trace, node: str, heartbeat: str, options: KitOptions) -> None:
        self.bus = bus
        self.trace = trace
        self.options = options
        self.lenient = Lenient()
        self.codec = FrameCodec(node=node)
        self.own_ids = {m.frame_id for m in self.codec.db.messages if node in m.senders}
        self.heartbeat_name = heartbeat
        self.hb_tx = self.codec.tx(heartbeat)
        self.state = "READY"
        self.layout = options.layout
        self.heartbeats_on = True
        self._last_hb = -1e9
        self.dut_state: str | None = None
        self.dut_layout: int | None = None
        self.dut_rejected = 0
        self.dut_seen = False

    # -- sending --------------------------------------------------------------------------------
    def send(self, msg: can.Message) -> Seen:
        """Send ``msg`` and record it."""
        self.bus.send(msg)
        return self.trace.add(self.lenient.decode(msg, sent=True))

    def send_raw(self, frame_id: int, data: bytes, fd: bool = False) -> Seen:
        """Send a frame built byte by byte (an injected bad one)."""
        return self.send(can.Message(arbitration_id=frame_id, data=bytes(data), is_extended_id=False, is_fd=fd,
                                     bitrate_switch=fd))

    def copy_of(self, seen: Seen) -> can.Message:
        """A frame with the bytes of an earlier one (a replay)."""
        fd = len(seen.data) > 8
        return can.Message(arbitration_id=seen.frame_id, data=seen.data, is_extended_id=False, is_fd=fd,
                           bitrate_switch=fd)

    def heartbeat(self, force: bool = False, tx: Any = None, state: str | None = None) -> None:
        """The kit's heartbeat when due (``force``: now), unless heartbeats are switched off."""
        now = time.monotonic()
        if not (force or (self.heartbeats_on and now - self._last_hb >= HEARTBEAT_PERIOD)):
            return
        late = now - self._last_hb - HEARTBEAT_PERIOD  # on a 100 ms grid: no drift
        self._last_hb = now - late if 0.0 < late < HEARTBEAT_PERIOD and not force else now
        tx = tx or self.hb_tx
        self.send(tx.encode(STATES[state or self.state], 0, PROTOCOL_VERSION, LAYOUTS[self.layout]))

    # -- receiving ------------------------------------------------------------------------------
    def receive(self, timeout: float) -> Seen | None:
        """The next frame of the DUT within ``timeout`` [s] (heartbeats of the kit go on), or None."""
        end = time.monotonic() + max(0.0, timeout)
        while True:
            self.heartbeat()
            now = time.monotonic()
            try:
                due = self._last_hb + HEARTBEAT_PERIOD - now if self.heartbeats_on else HEARTBEAT_PERIOD
                msg = self.bus.recv(max(0.0, min(end - now, HEARTBEAT_PERIOD, due)))
            except BusLost:
                self.trace.notes.append("the bus was lost")
                raise
            if msg is not None:
                if msg.arbitration_id in self.own_ids:  # the kit's own frames on a multicast bus
                    continue
                seen = self.lenient.decode(msg, sent=False)
                self.trace.add(seen)
                self._note(seen)
                return seen
            if time.monotonic() >= end:
                return None

    def _note(self, seen: Seen) -> None:
        if seen.name.endswith("Heartbeat"):
            self.dut_seen = True
            self.dut_state = STATE_NAMES.get(int(seen.get("State")), "?")
            self.dut_layout = int(seen.get("Layout"))
            self.dut_rejected = int(seen.get("Rejected"))

    def wait_for(self, predicate: Any, timeout: float) -> Seen | None:
        """Receive until a DUT frame satisfies ``predicate`` (returned) or ``timeout`` [s] (None)."""
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return None
            seen = self.receive(left)
            if seen is not None and predicate(seen):
                return seen

    def listen(self, duration: float) -> None:
        """Receive (and record) everything for ``duration`` [s]."""
        end = time.monotonic() + duration
        while time.monotonic() < end:
            self.receive(end - time.monotonic())

    def wait_dut(self) -> bool:
        """Wait for the DUT's first heartbeat (`KitOptions.wait`); False when none came."""
        got = self.wait_for(lambda s: s.name.endswith("Heartbeat"), self.options.wait)
        if got is None:
            self.trace.notes.append(f"no heartbeat of the DUT within {self.options.wait} s")
            return False
        self.trace.mark("dut_seen", got.t)
        return True
