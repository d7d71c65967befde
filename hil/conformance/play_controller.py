"""The kit as the controller, against a rig under test (``flexlink conformance --role rig``).

The kit answers every step of the rig with 0 V (the safest command a kit can give a real robot)
and, per scenario, misbehaves on purpose:

=====================  =================================================================================
scenario               what the kit does
=====================  =================================================================================
``nominal``            waits 0.3 s after the rig's first heartbeat before its own READY (the rig must not
                       step), answers every step; at the steps of `INJECT_STEPS` it first sends one bad
                       command (bad CRC, 7 bytes, 10.4 V with a valid CRC, a repeated frame, two replayed
                       old commands), then the genuine one; answers the rig's FINISHED with FINISHED
``command_timeout``    stops answering at step `FAULT_STEP` (heartbeats go on)
``peer_fault``         sends ``FLX_CtrlFault(SHUTDOWN)`` at step `FAULT_STEP`
``heartbeat_timeout``  stops its heartbeats at step `FAULT_STEP` (commands go on)
``restart``            from step `FAULT_STEP`, heartbeats READY of a "restarted" controller (counter from 0)
=====================  =================================================================================
"""

from __future__ import annotations

import logging
import time

from hil.conformance.player import FAULT_STEP, HOLD, INJECT_STEPS, NO_ANSWER_WAIT, KitOptions, Player
from hil.conformance.trace import Seen, Trace
from hil.bus import LinkBus
from hil.protocol import (COMMAND, COMMAND_FD, CTRL_FAULT, CTRL_HEARTBEAT, FAULT_CODES, LAYOUT_NAMES, RIG_FAULT,
                          RIG_HEARTBEAT, SENSORS1, STEP_FD, SYNC, TORQUES, FrameCodec, extend_step)

logger = logging.getLogger(__name__)

SCENARIOS = ("nominal", "command_timeout", "peer_fault", "heartbeat_timeout", "restart")
STEP_FRAMES = {TORQUES, SENSORS1, STEP_FD}
INJECTIONS = ("crc", "length", "range", "repeated", "replay")


class ControllerPlayer(Player):
    """The kit playing the controller in one scenario against a rig (see the module docstring)."""

    def __init__(self, bus: LinkBus, trace: Trace, options: KitOptions) -> None:
        super().__init__(bus, trace, "Controller", CTRL_HEARTBEAT, options)
        self.next_step: int | None = None
        self.answered: dict[int, Seen] = {}
        self.injected = 0
        self.dut_mode: int | None = None

    def step_of(self, seen: Seen) -> int | None:
        """Full step number of a rig step frame (classic: extended from the timebase)."""
        if seen.name == STEP_FD:
            return int(seen.get("Step"))
        if self.next_step is None:
            return None
        return extend_step(self.next_step, int(seen.get("Step")))

    def command(self, step: int) -> Seen:
        """The genuine 0 V answer of ``step`` in the DUT's layout."""
        fd = self.layout == "fd"
        tx = self.codec.tx(COMMAND_FD if fd else COMMAND)
        seen = self.send(tx.encode(step if fd else step % 4096, 0.0, 0.0))
        self.answered[step] = seen
        if self.state == "READY" and "restarted" not in self.trace.marks:
            self.state = "RUNNING"
        return seen

    def inject(self, kind: str, step: int) -> None:
        """One bad command before the genuine answer of ``step``."""
        fd = self.layout == "fd"
        name = COMMAND_FD if fd else COMMAND
        fast = self.codec.fast(name)
        tx = self.codec.tx(name)
        echo = step if fd else step % 4096
        if kind in ("crc", "length", "range"):
            buf = bytearray(fast.length)
            counter = tx.counter  # the next counter: only the defect makes the frame wrong
            fast.encode_into(buf, counter, echo, 0.0, 0.0)
            if kind == "crc":
                buf[0] ^= 0x5A
            elif kind == "length":
                buf = buf[:-1]
            else:  # Q1 = 10.4 V (beyond +-10 V), the CRC recomputed: only the range is wrong
                q = fast.index["Q1"]
                sig = fast.sigs[q]
                raw = int.from_bytes(buf, "little") & ~(sig.mask << sig.start)
                raw |= (round(10.4 / sig.scale) & sig.mask) << sig.start
                buf = bytearray(raw.to_bytes(fast.length, "little"))
                buf[0] = fast.crc(buf, counter)
            self.send_raw(fast.frame_id, bytes(buf), fd)
        elif kind == "repeated":
            last = self.answered.get(step - 1)
            if last is not None:
                self.send(self.copy_of(last))
        else:  # two consecutive replayed old frames (the sequence of issue 14)
            for old in (step - 3, step - 2):
                if old in self.answered:
                    self.send(self.copy_of(self.answered[old]))
        self.injected += 1 if kind != "replay" else 2

    def _window(self, scenario: str) -> float:
        """Longest the rig may take to react to the fault of ``scenario`` (its timeouts + allowance)."""
        from hil.timeouts import default_data_timeout

        o = self.options
        mode = "realtime" if self.dut_mode == 1 else "lockstep"
        ts = 0.002
        for f in reversed(self.trace.dut()):
            if f.name in (SYNC, STEP_FD) and f.get("Period") > 0:
                ts = f.get("Period") * 1e-6
                break
        data = (o.data_timeout or default_data_timeout(mode, ts)).in_seconds(ts)
        hb = o.heartbeat_timeout.in_seconds(ts) if o.heartbeat_timeout else max(0.5, data)
        slip = 2.0 if mode == "realtime" else 0.0  # counted in the rig's periods: host stalls stretch it
        return {"command_timeout": data + slip, "heartbeat_timeout": hb}.get(scenario, 1.0) + 0.5

    def run(self, scenario: str) -> None:
        """Play ``scenario`` until the rig's reaction was seen (or the time limit)."""
        o = self.options
        self.heartbeats_on = False
        if not self.wait_dut():
            return
        # START-1: the rig must not step before our READY heartbeat
        self.listen(HOLD)
        if self.dut_layout is not None:
            self.layout = LAYOUT_NAMES.get(self.dut_layout, "classic")
        self.heartbeats_on = True
        self.trace.mark("kit_ready")
        self.heartbeat(force=True)
        end = time.monotonic() + o.limit
        restarted = FrameCodec(node="Controller")
        faulted_at: float | None = None
        finished_at: float | None = None
        while time.monotonic() < end:
            if "fault" in self.trace.marks:  # no need to wait beyond the reaction's window
                end = min(end, self.trace.marks["fault"] + self._window(scenario) + HOLD)
            seen = self.receive(max(0.0, min(0.5, end - time.monotonic())))
            now = time.monotonic()
            if faulted_at is not None and now - faulted_at > HOLD:
                return
            if finished_at is not None and now - finished_at > HOLD:
                return
            if seen is None:
                continue
            if seen.name == RIG_FAULT and faulted_at is None:
                faulted_at = seen.t
                continue
            if seen.name == RIG_HEARTBEAT:
                state = self.dut_state
                if state == "FINISHED" and finished_at is None:
                    finished_at = seen.t
                    self.state = "FINISHED"
                    self.heartbeat(force=True)
                elif state in ("SAFE_STOP", "FAULT") and faulted_at is None:
                    faulted_at = seen.t
                continue
            if seen.name == SYNC:
                self.next_step = int(seen.get("Step"))
                self.dut_mode = int(seen.get("Mode"))
                continue
            if seen.name not in STEP_FRAMES or faulted_at is not None or finished_at is not None:
                continue
            step = self.step_of(seen)
            if step is None:
                continue
            if seen.name == STEP_FD:
                self.dut_mode = int(seen.get("Mode"))
            self.next_step = step + 1
            if step == FAULT_STEP and scenario != "nominal" and "fault" not in self.trace.marks:
                self.trace.mark("fault", seen.t)
                if scenario == "command_timeout":
                    self.trace.mark("stopped_answering", seen.t)
                elif scenario == "peer_fault":
                    self.send(self.codec.tx(CTRL_FAULT).encode(FAULT_CODES["SHUTDOWN"], step))
                    self.state = "SAFE_STOP"
                    self.heartbeat(force=True)
                    self.trace.mark("fault_sent")
                    continue
                elif scenario == "heartbeat_timeout":
                    self.heartbeats_on = False
                    self.trace.mark("heartbeats_stopped", self._last_hb)
                elif scenario == "restart":
                    self.hb_tx = restarted.tx(CTRL_HEARTBEAT)
                    self.state = "READY"
                    self.trace.mark("restarted")
                    self.heartbeat(force=True)
            if scenario == "command_timeout" and step >= FAULT_STEP:
                continue
            if scenario == "peer_fault" and step >= FAULT_STEP:
                continue
            if scenario == "nominal" and step in INJECT_STEPS:
                kind = INJECTIONS[INJECT_STEPS.index(step)]
                self.trace.mark(f"inject_{kind}")
                self.inject(kind, step)
                if self.dut_mode == 0:
                    self.listen(NO_ANSWER_WAIT)  # E2E-5: a rig acting on the bad frame would step now
                self.trace.mark(f"genuine_{kind}")
            self.command(step)
        if "fault" in self.trace.marks:
            self.trace.notes.append(f"scenario {scenario}: no reaction of the rig within "
                                    f"{self._window(scenario):.3g} s of the kit's fault")
        else:
            self.trace.notes.append(f"scenario {scenario} hit the kit's time limit of {o.limit} s")


def play(bus: LinkBus, trace: Trace, scenario: str, options: KitOptions) -> ControllerPlayer:
    """Run one scenario of ``--role rig``; returns the player (its trace is ``trace``)."""
    player = ControllerPlayer(bus, trace, options)
    player.run(scenario)
    return player


