"""The kit as the rig, against a controller under test (``flexlink conformance --role controller``).

The kit is a rig of the layout and period it is given (``--fd``, ``--channels``, ``--sample-time``)
whose sensors read 0 (a robot at rest), in lock-step (it waits up to 2 s for each command, and steps
no faster than one step per Ts) or in real time (it steps every Ts, answered or not), and per
scenario misbehaves on purpose:

=====================  =================================================================================
scenario               what the kit does
=====================  =================================================================================
``nominal``            `NOMINAL_STEPS` steps; at the steps of `INJECT_STEPS` it first sends one bad SYNC
                       (bad CRC, one byte short, a sensor out of range with a valid CRC, two replayed old
                       SYNCs, a repeated SYNC), then the genuine one; then FINISHED
``period_mismatch``    announces a Period 1000 us longer than Ts
``late_join``          starts its session at step 1000
``sensor_timeout``     stops stepping at step `FAULT_STEP` (heartbeats go on)
``peer_fault``         sends ``FLX_RigFault(SHUTDOWN)`` at step `FAULT_STEP`
``heartbeat_timeout``  stops its heartbeats at step `FAULT_STEP` (steps go on)
``restart``            from step `FAULT_STEP`, heartbeats READY of a "restarted" rig (counter from 0)
=====================  =================================================================================
"""

from __future__ import annotations

import logging
import time

from hil.bus import LinkBus
from hil.conformance.player import FAULT_STEP, HOLD, INJECT_STEPS, NO_ANSWER_WAIT, NOMINAL_STEPS, KitOptions, Player
from hil.conformance.trace import Seen, Trace
from hil.pacing import DeadlineClock
from hil.protocol import (COMMAND, COMMAND_FD, CTRL_FAULT, CTRL_HEARTBEAT, FAULT_CODES, MODES, RIG_FAULT,
                          RIG_HEARTBEAT, SYNC, FrameCodec, step_layout)
from hil.timeouts import LOCKSTEP_TIMEOUT_S, default_data_timeout

logger = logging.getLogger(__name__)

SCENARIOS = ("nominal", "period_mismatch", "late_join", "sensor_timeout", "peer_fault", "heartbeat_timeout",
             "restart")
INJECTIONS = ("crc", "length", "range", "replay", "repeated")
LATE_JOIN_STEP = 1000


class RigPlayer(Player):
    """The kit playing the rig in one scenario against a controller (see the module docstring)."""

    def __init__(self, bus: LinkBus, trace: Trace, options: KitOptions) -> None:
        super().__init__(bus, trace, "Rig", RIG_HEARTBEAT, options)
        self.ts = float(options.sample_time)
        self.period_us = int(round(self.ts * 1e6))
        self.steps = step_layout(options.layout, options.channels)
        self.realtime = options.mode == "realtime"
        self.sent_steps: dict[int, list[Seen]] = {}
        self.commands: dict[int, Seen] = {}
        self.injected = 0
        self.stopped = False
        self.finished = False

    def _send_step(self, k: int, period_us: int) -> list[Seen]:
        out = []
        for name in self.steps.rig_frames:
            tx = self.codec.tx(name)
            values = []
            for sig in tx.signals:
                values.append(k % self.steps.step_modulo if sig == "Step" else
                              MODES[self.options.mode] if sig == "Mode" else
                              period_us if sig == "Period" else 0.0)
            out.append(self.send(tx.encode(*values)))
        self.sent_steps[k] = out
        return out

    def _timebase(self, k: int, period_us: int) -> None:
        if self.steps.timebase:
            self.send(self.codec.tx(SYNC).encode(MODES[self.options.mode], k, period_us))

    def inject(self, kind: str, k: int) -> None:
        """One bad SYNC (the step frame) before the genuine frames of step ``k``."""
        name = self.steps.step_frame
        fast = self.codec.fast(name)
        tx = self.codec.tx(name)
        fd = fast.is_fd
        if kind in ("crc", "length", "range"):
            values = [k % self.steps.step_modulo if s == "Step" else MODES[self.options.mode] if s == "Mode" else
                      self.period_us if s == "Period" else 0.0 for s in fast.signals]
            buf = bytearray(fast.length)
            counter = tx.counter
            fast.encode_into(buf, counter, *values)
            if kind == "crc":
                buf[0] ^= 0x5A
            elif kind == "length":
                buf = buf[:-1]
            else:  # a torque of 0.52 N m (beyond +-0.5, inside the 20 bits), the CRC recomputed: only the range is wrong
                gamma = fast.index["Gamma1"]
                sig = fast.sigs[gamma]
                raw = int.from_bytes(buf, "little") & ~(sig.mask << sig.start)
                raw |= (round(0.52 / sig.scale) & sig.mask) << sig.start
                buf = bytearray(raw.to_bytes(fast.length, "little"))
                buf[0] = fast.crc(buf, counter)
            self.send_raw(fast.frame_id, bytes(buf), fd)
            self.injected += 1
        elif kind == "replay":  # two consecutive replayed old SYNCs (the sequence of issue 14)
            for old in (k - 3, k - 2):
                if old in self.sent_steps:
                    self.send(self.copy_of(self.sent_steps[old][-1]))
                    self.injected += 1
        else:  # the last SYNC again
            if k - 1 in self.sent_steps:
                self.send(self.copy_of(self.sent_steps[k - 1][-1]))
                self.injected += 1

    def _absorb(self, seen: Seen | None) -> None:
        if seen is None:
            return
        if seen.name in (COMMAND, COMMAND_FD):
            echo = int(seen.get("StepEcho"))
            for k in sorted(self.sent_steps, reverse=True)[:8]:
                if k % self.steps.step_modulo == echo:
                    self.commands.setdefault(k, seen)
                    break
        elif seen.name == CTRL_FAULT or (seen.name == CTRL_HEARTBEAT and self.dut_state in ("SAFE_STOP", "FAULT")):
            if not self.stopped:
                self.stopped = True
                self.trace.mark("dut_stopped", seen.t)
        elif seen.name == CTRL_HEARTBEAT and self.dut_state == "FINISHED" and not self.finished:
            self.finished = True
            self.trace.mark("dut_finished", seen.t)

    def _serve(self, k: int) -> None:
        """After step k's frames: lock-step waits for its command, real time for the next deadline."""
        if self.realtime:
            while True:
                left = self.clock.deadline(k + 1) - time.perf_counter()
                if left <= 0:
                    return
                self._absorb(self.receive(left))
        start = time.monotonic()
        end = start + LOCKSTEP_TIMEOUT_S
        while k not in self.commands and not self.stopped and time.monotonic() < end:
            self._absorb(self.receive(end - time.monotonic()))
        # lock-step, but never faster than one step per Ts (keeps the traces of long scenarios small)
        while not self.stopped and time.monotonic() - start < self.ts:
            self._absorb(self.receive(self.ts - (time.monotonic() - start)))

    def _window(self, scenario: str) -> float:
        """Longest the controller may take to react to the fault of ``scenario`` (+ allowance)."""
        o = self.options
        data = (o.data_timeout or default_data_timeout(o.mode, self.ts)).in_seconds(self.ts)
        hb = o.heartbeat_timeout.in_seconds(self.ts) if o.heartbeat_timeout else max(0.5, data)
        return {"sensor_timeout": data, "heartbeat_timeout": hb}.get(scenario, 1.0) + 0.5

    def run(self, scenario: str) -> None:
        """Play ``scenario`` until the controller's reaction was seen (or the time limit)."""
        o = self.options
        self.state = "READY"
        if not self.wait_dut():
            return
        ready = self.wait_for(lambda s: s.name == CTRL_HEARTBEAT and self.dut_state == "READY", o.wait)
        if ready is None:
            self.trace.notes.append("the controller never sent a READY heartbeat")
            return
        first = LATE_JOIN_STEP if scenario == "late_join" else 0
        period = self.period_us + 1000 if scenario == "period_mismatch" else self.period_us
        self.heartbeat(force=True)
        self.trace.mark("kit_ready")
        self.clock = DeadlineClock(self.ts)
        self.clock.start(time.perf_counter() - first * self.ts)
        end = time.monotonic() + o.limit
        restarted = FrameCodec(node="Rig")
        last = first + NOMINAL_STEPS if scenario == "nominal" else first + 100000
        k = first
        self.state = "RUNNING"
        self._timebase(first, period)
        while k < last and time.monotonic() < end and not self.stopped:
            if "fault" in self.trace.marks:  # the reaction's window is over: stop stepping
                end = min(end, self.trace.marks["fault"] + self._window(scenario))
            if self.realtime:
                self.clock.wait_until(self.clock.deadline(k))
            if k == FAULT_STEP and scenario in ("sensor_timeout", "peer_fault", "heartbeat_timeout", "restart"):
                self.trace.mark("fault")
                if scenario == "sensor_timeout":
                    self.trace.mark("stopped_stepping")
                    break
                if scenario == "peer_fault":
                    self.send(self.codec.tx(RIG_FAULT).encode(FAULT_CODES["SHUTDOWN"], k))
                    self.state = "SAFE_STOP"
                    self.heartbeat(force=True)
                    self.trace.mark("fault_sent")
                    break
                if scenario == "heartbeat_timeout":
                    self.heartbeats_on = False
                    self.trace.mark("heartbeats_stopped", self._last_hb)
                if scenario == "restart":
                    self.hb_tx = restarted.tx(RIG_HEARTBEAT)
                    self.state = "READY"
                    self.trace.mark("restarted")
                    self.heartbeat(force=True)
            if scenario == "nominal" and k in INJECT_STEPS:
                kind = INJECTIONS[INJECT_STEPS.index(k)]
                self.trace.mark(f"inject_{kind}")
                self.inject(kind, k)
                if not self.realtime:
                    end_wait = time.monotonic() + NO_ANSWER_WAIT
                    while time.monotonic() < end_wait:
                        self._absorb(self.receive(end_wait - time.monotonic()))
                self.trace.mark(f"genuine_{kind}")
            self._send_step(k, period)
            self._serve(k)
            if self.steps.timebase and k % max(1, int(round(0.1 / self.ts))) == 0 and k > first:
                self._timebase(k + 1, period)
            k += 1
        if scenario == "nominal" and not self.stopped:
            self.state = "FINISHED"
            self.trace.mark("kit_finished")
            self.heartbeat(force=True)
            deadline = time.monotonic() + HOLD + 0.2
            while time.monotonic() < deadline:
                self._absorb(self.receive(deadline - time.monotonic()))
            return
        # the fault scenarios: wait for the reaction (at most its window), then listen a little more
        deadline = self.trace.marks.get("fault", time.monotonic()) + self._window(scenario)
        while not self.stopped and time.monotonic() < deadline:
            self._absorb(self.receive(min(0.5, deadline - time.monotonic())))
        end_hold = time.monotonic() + HOLD
        while time.monotonic() < end_hold:
            self._absorb(self.receive(end_hold - time.monotonic()))


def play(bus: LinkBus, trace: Trace, scenario: str, options: KitOptions) -> RigPlayer:
    """Run one scenario of ``--role controller``; returns the player (its trace is ``trace``)."""
    player = RigPlayer(bus, trace, options)
    player.run(scenario)
    return player
