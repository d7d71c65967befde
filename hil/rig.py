"""The virtual rig's port: the FMU co-simulation of a robot behind the flexlink CAN protocol.

`CanRigPort` is the master's controller port (`cosim.port.ControllerPort`): at every communication
point t_k it sends the measured signals in the step frames of its layout (`hil.protocol.StepLayout`:
classic CAN ``FLX_Angles`` + ``FLX_Torques`` for a 2-channel robot, ``FLX_Sensors1`` for a
1-channel one, or ``FLX_StepFD`` on CAN FD), the last of which is the step's SYNC, and waits for the
command echoing k (``FLX_Command`` / ``FLX_CommandFD``), which the master then holds over
[t_k, t_k + Ts) -- exactly what the real robot's firmware does, so the controller cannot tell the
rig from hardware. Classic layout: ``FLX_Sync`` (the timebase: full step, mode, period) goes before
step 0 and then every 100 ms after a step's command, with the heartbeat, off the command's path.
The step frames are re-encoded in place (`hil.protocol.TxFrame`): no cantools call per step.
`hil.rig_session.run_rig` runs a whole session (the master, signals, the report files).

* ``lockstep``: the rig waits for every command (up to the command timeout, default 2 s): results
  are deterministic and equal to the in-process run within the CAN scaling resolution.
* ``realtime``: step k starts at the wall-clock deadline ``t_start + k Ts`` (`DeadlineClock`: sleep,
  then spin the last 200 us); the command of step k must arrive before the next deadline less the
  time the FMU step needs (`STEP_MARGIN`), else the previous command is held and a deadline miss
  counted (late frames are counted and reported, never fatal before the timeout). A rig woken more
  than Ts/2 late (host stall) counts an overrun and lets its time slip by the lateness rather than
  rushing through the missed deadlines with no time left for the controller.

States (its heartbeat): READY until it sees the controller's READY heartbeat (a controller that is
RUNNING belongs to another session: refused), RUNNING while stepping, then FINISHED, or SAFE_STOP
after a safety reaction (0 V from that step on, ``FLX_RigFault``, no more step frames; the virtual
rig goes on simulating the robot at 0 V to the end of its run, sending SAFE_STOP heartbeats).

Safety reactions: the command timeout (default `hil.timeouts.default_data_timeout`, counted in
the rig's own periods: that many consecutive SYNCs without an answer in their window, so a host
stall that freezes both processes does not trip it while a dead controller trips it after exactly
that many periods; before the very first command 0 V is applied anyway and the controller gets
`FIRST_COMMAND_TIMEOUT` to start), no controller heartbeat for the heartbeat timeout, a controller
fault frame or a ``SAFE_STOP``/``FAULT`` heartbeat, a restarted controller (heartbeat READY after
its first command), an E2E failure (two senders of one id, or two answers to one step), a sensor
value outside its DBC range, SIGINT/SIGTERM (``SHUTDOWN``: the run then ends at once). A
controller of another protocol version or layout -> ``FLX_RigFault(PROTOCOL_MISMATCH)``: refused
before the run, 0 V during it.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from hil.bus import LinkBus
from hil.errors import FrameRejected, LinkError, LinkTimeout, ProtocolError
from hil.link_report import LinkReport
from hil.node import StopSignals
from hil.pacing import DeadlineClock, latency_stats
from hil.protocol import (CTRL_FAULT, CTRL_HEARTBEAT, FAULT_CODES, FAULT_NAMES, HEARTBEAT_PERIOD, LAYOUT_NAMES,
                          LAYOUTS, MODES, PROTOCOL_VERSION, RIG_FAULT, RIG_HEARTBEAT, SENSOR_INDEX, SENSOR_SIGNALS,
                          STATE_NAMES, STATES, SYNC, FrameCodec, channels_of, command_index, measured_index,
                          step_layout)
from hil.timeouts import Timeout, default_data_timeout, parse_timeout
from hil.timeouts import heartbeat_timeout as _heartbeat_timeout

logger = logging.getLogger(__name__)

LOCKSTEP_COMMAND_TIMEOUT = 2.0
FIRST_COMMAND_TIMEOUT = 2.0
"""Seconds the rig waits for the very first command (0 V is applied meanwhile) [s]."""
STEP_MARGIN = 100e-6
"""Least time kept free before the next deadline for the FMU step [s] (real time); the rig keeps
twice the step cost it observes (exponential average over ~20 steps) when that is more, at most
0.3 Ts."""
MIN_WINDOW = 0.5
"""Shortest command window, as a fraction of Ts after the SYNC (real time)."""
MISSED_STEPS_KEPT = 200
"""The report lists the first this many missed steps (`CanRigPort.timing`)."""
_STEP, _MODE, _PERIOD = -1, -2, -3  # non-sensor values of a step frame


class RigShutdown(LinkError, RuntimeError):
    """The rig was asked to stop (SIGINT/SIGTERM); the fault frame and SAFE_STOP heartbeat are sent."""


class CanRigPort:
    """The master-side port of the virtual rig (see the module docstring).

    Parameters
    ----------
    bus : LinkBus
    measured, commands : sequence of str
        The system's measured-signal and command names.
    sample_time : float
        The system's step Ts [s].
    mode : str
        ``"lockstep"`` or ``"realtime"``.
    command_timeout : Timeout, str or float, optional
        No command for this long -> 0 V and stop (``"25p"``, ``"50ms"``, seconds; default
        `hil.timeouts.default_data_timeout`). Real time counts it in whole periods.
    layout : str
        ``"classic"`` (default) or ``"fd"``: the per-step frames (`hil.protocol.StepLayout`; the
        classic one has one rig frame per step for a 1-channel system, two for a 2-channel one).
    heartbeat_timeout : Timeout, str or float, optional
        No controller heartbeat for this long during the session -> 0 V and stop (default
        `hil.timeouts.HEARTBEAT_TIMEOUT_S`, at least the command timeout).
    stop : StopSignals, optional
        A received SIGINT/SIGTERM stops the session (``SHUTDOWN``; `exchange` raises `RigShutdown`).
    """

    def __init__(self, bus: LinkBus, measured: tuple[str, ...], commands: tuple[str, ...], sample_time: float,
                 mode: str = "realtime", command_timeout: Timeout | str | float | None = None,
                 layout: str = "classic", heartbeat_timeout: Timeout | str | float | None = None,
                 stop: StopSignals | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r}: choose lockstep or realtime")
        self.bus = bus
        self.mode = mode
        self.stop = stop
        self.measured = tuple(measured)
        self.commands = tuple(commands)
        self.sample_time: float | None = float(sample_time)
        self.ts = float(sample_time)
        self.period_us = int(round(self.ts * 1e6))
        if not 1 <= self.period_us <= 65535:
            raise ProtocolError(f"Ts = {self.ts} s: the protocol carries periods of 1 us .. 65.535 ms")
        given = (default_data_timeout(mode, self.ts) if command_timeout is None
                 else parse_timeout(command_timeout, "--command-timeout"))
        self.command_periods = given.in_periods(self.ts)
        self.command_timeout = (self.command_periods * self.ts if mode == "realtime"
                                else given.in_seconds(self.ts))
        self.hb_timeout = _heartbeat_timeout(heartbeat_timeout, self.command_timeout, self.ts)
        self._meas_idx = measured_index(self.measured)
        self._cmd_idx = command_index(self.commands)
        self.layout = step_layout(layout, channels_of(self.measured + self.commands))
        self.codec = FrameCodec(node="Rig")
        # per-step frames: a reusable TxFrame each and where its values come from (sensor index >= 0,
        # or the step residue / mode / period)
        self._step_tx: list[tuple[Any, list[int]]] = []
        for name in self.layout.rig_frames:
            tx = self.codec.tx(name)
            plan = []
            for sig in tx.signals:
                if sig in SENSOR_INDEX:
                    plan.append(SENSOR_INDEX[sig])
                else:
                    plan.append({"Step": _STEP, "Mode": _MODE, "Period": _PERIOD}[sig])
            self._step_tx.append((tx, plan))
        cmd = self.codec.rx(self.layout.command)
        self._cmd_echo = cmd.index["StepEcho"]
        self._cmd_pos = [cmd.index[s] for s in ("Q1", "Q2")]
        self._ctrl_hb_id = self.codec.fast(CTRL_HEARTBEAT).frame_id
        self._sync_tx = self.codec.tx(SYNC)
        self._hb_tx = self.codec.tx(RIG_HEARTBEAT)
        self.report = LinkReport("rig", counts=self.codec.counts)
        self.report.extra.update({"layout": self.layout.name, "frames_per_step": self.layout.frames_per_step,
                                  "protocol_version": PROTOCOL_VERSION, "bus": bus.description})
        self.clock = DeadlineClock(self.ts)
        # what the controller's heartbeats told so far: kept by `reset` (the master resets its port
        # at the start of the run, after `wait_for_controller` saw the controller)
        self.peer_state = "UNKNOWN"
        self.peer_version: int | None = None
        self.peer_layout: int | None = None
        self.peer_fault: str | None = None
        self._peer_hb_time: float | None = None
        self.reset()

    def reset(self) -> None:
        """Back to step 0 (a new run); the controller's last heartbeat stays known."""
        self.k = 0
        self.held = np.zeros(len(self.commands))
        self.safe_stopped_at: int | None = None
        self.latency: list[float] = []
        self.misses = 0
        self.missed_steps: list[int] = []
        self.longest_miss_run = 0
        self.overruns = 0
        self.late_commands = 0
        self._last_cmd_time: float | None = None
        self.last_command_step: int | None = None
        self._missed_in_row = 0
        self._returned_at: float | None = None
        self._step_cost = 0.0
        self.slip = 0.0
        self._last_heartbeat = -1e9
        self._last_timebase = -1e9
        self._sensors = [0.0] * len(SENSOR_SIGNALS)
        self.state = "READY"
        self.codec.monitor.reset()

    # -- frames ---------------------------------------------------------------------------------
    def heartbeat(self, state: str | None = None, force: bool = False) -> None:
        """Send the rig heartbeat when due (or now with ``force``); ``state`` default: the port's."""
        now = time.monotonic()
        if force or now - self._last_heartbeat >= HEARTBEAT_PERIOD:
            late = now - self._last_heartbeat - HEARTBEAT_PERIOD  # on a 100 ms grid: no drift
            self._last_heartbeat = now - late if 0.0 < late < HEARTBEAT_PERIOD and not force else now
            if state is None:
                state = self.state
            self.bus.send(self._hb_tx.encode(STATES[state], min(self.codec.counts.total, 65535), PROTOCOL_VERSION,
                                             LAYOUTS[self.layout.name]))

    def _timebase(self, step: int) -> None:
        """Classic layout: ``FLX_Sync`` announcing ``step`` as the next step."""
        self._last_timebase = time.monotonic()
        self.bus.send(self._sync_tx.encode(MODES[self.mode], step & 0xFFFFFFFF, self.period_us))

    def _mismatch(self) -> str | None:
        """Why the controller's heartbeat shows another protocol version or layout (None: it does not)."""
        if self.peer_version is not None and self.peer_version != PROTOCOL_VERSION:
            return (f"the controller speaks protocol version {self.peer_version}, this rig version "
                    f"{PROTOCOL_VERSION}: update the older side")
        if self.peer_layout is not None and self.peer_layout != LAYOUTS[self.layout.name]:
            other = LAYOUT_NAMES.get(self.peer_layout, str(self.peer_layout))
            return (f"the controller runs the {other} layout, this rig the {self.layout.name} layout: give both "
                    "the same (--fd on both or on neither)")
        return None

    def _handle(self, msg: Any, k: int) -> list[float] | None:
        """Process one received frame; returns the command values when it is the command of step k
        (``k < 0``: before the start)."""
        try:
            frame = self.codec.decode_fast(msg, time.monotonic())
        except FrameRejected as exc:
            logger.warning("rejected: %s", exc)
            mon = self.codec.monitor
            if mon.invalid is not None and self.safe_stopped_at is None and k >= 0:
                self._safe_stop(k, "E2E_ERROR", mon.invalid_reason)
            return None
        if frame is None:
            return None
        role = frame.role
        if role == "command":
            if frame.layout != self.layout.name:
                if self.safe_stopped_at is None and k >= 0:
                    self._safe_stop(k, "PROTOCOL_MISMATCH", f"the controller answers with {frame.name} "
                                                            f"({frame.layout} layout), this rig runs the "
                                                            f"{self.layout.name} layout")
                return None
            v = frame.values
            echo = v[self._cmd_echo]
            modulo = self.layout.step_modulo
            if echo != k % modulo:
                last = self.last_command_step
                if last is not None and echo == last % modulo and self.safe_stopped_at is None and k >= 0:
                    self._safe_stop(k, "E2E_ERROR", f"a second command answering step {last} (counter "
                                                    f"{frame.counter}): two controllers on the bus; one per rig")
                self.late_commands += 1
                return None
            return [v[p] for p in self._cmd_pos]
        if frame.name == CTRL_HEARTBEAT:
            self.peer_state = STATE_NAMES.get(int(frame.get("State")), "?")
            self.peer_version, self.peer_layout = int(frame.get("Version")), int(frame.get("Layout"))
            self._peer_hb_time = time.monotonic()
            why = self._mismatch()
            if k < 0 or self.safe_stopped_at is not None:
                return None
            if why is not None:
                self._safe_stop(k, "PROTOCOL_MISMATCH", why)
            elif self.peer_state in ("SAFE_STOP", "FAULT"):
                self._safe_stop(k, "PEER_FAULT", f"controller heartbeat reports {self.peer_state}")
            elif self.peer_state in ("INIT", "READY") and self.last_command_step is not None:
                self._safe_stop(k, "PEER_FAULT", f"the controller restarted (heartbeat {self.peer_state} after its "
                                                 f"command of step {self.last_command_step}): its session is lost")
        elif frame.name == CTRL_FAULT:
            code = FAULT_NAMES.get(int(frame.get("Code")), str(frame.get("Code")))
            if k < 0:  # before the start: wait_for_controller refuses to start
                self.peer_fault = code
            elif self.safe_stopped_at is None:
                self._safe_stop(k, "PEER_FAULT", f"the controller reported fault {code}")
        return None

    def _safe_stop(self, k: int, code: str, reason: str) -> None:
        """0 V from step ``k`` on, ``FLX_RigFault(code, k)``, heartbeat SAFE_STOP."""
        self.safe_stopped_at = k
        self.state = "SAFE_STOP"
        self.held[:] = 0.0
        r = self.report
        r.ok, r.code, r.reason = False, code, f"{reason}: 0 V applied from step {k} (t = {k * self.ts:.6g} s)"
        logger.error("rig safe stop: %s", r.reason)
        self.bus.send(self.codec.tx(RIG_FAULT).encode(FAULT_CODES[code], max(k, 0)))
        self.heartbeat("SAFE_STOP", force=True)

    def fault(self, code: str, reason: str) -> None:
        """Stop from outside the step loop (an internal error, a signal): 0 V, fault frame, SAFE_STOP
        heartbeat (once; a rig already stopped only repeats its heartbeat)."""
        if self.safe_stopped_at is None:
            self._safe_stop(self.k, code, reason)
        else:
            self.heartbeat("SAFE_STOP", force=True)

    def _check_stop(self, k: int) -> None:
        stop = self.stop
        if stop is not None and stop.received is not None:
            self.fault("SHUTDOWN", f"{stop.received} received: rig stopped")
            raise RigShutdown(f"{stop.received} received: the rig stopped at step {k} (fault frame SHUTDOWN sent)")

    def _controller_heartbeat_lost(self, now: float) -> bool:
        """True when no controller heartbeat was accepted for the heartbeat timeout, judged after the
        frames already queued are handled (a stall of this process does not trip it)."""
        if self._peer_hb_time is None or now - self._peer_hb_time <= self.hb_timeout:
            return False
        while self.safe_stopped_at is None:
            msg = self.bus.recv(0.0)
            if msg is None:
                break
            self._handle(msg, self.k - 1)
        return self.safe_stopped_at is None and time.monotonic() - self._peer_hb_time > self.hb_timeout

    def wait_for_controller(self, timeout: float) -> None:
        """Send READY heartbeats until the controller's READY heartbeat is seen, then one more READY
        heartbeat (step 0 follows it at once).

        Raises
        ------
        LinkTimeout
            No controller heartbeat within ``timeout`` [s].
        ProtocolError
            The controller speaks another protocol version or layout (told with
            ``FLX_RigFault(PROTOCOL_MISMATCH)`` first), it is RUNNING another session, it reported
            a fault before the start, or its E2E frames fail (two controllers).
        RigShutdown
            SIGINT/SIGTERM while waiting.
        """
        end = time.monotonic() + timeout
        while True:
            self._check_stop(0)
            why = self._mismatch()
            if why is None and self.peer_state == "RUNNING":
                why = ("the controller is RUNNING another session (its heartbeat): one controller per rig session; "
                       "restart the controller")
            if why is None and self.codec.monitor.invalid is not None:
                why = self.codec.monitor.invalid_reason
            if why is not None:
                code = "E2E_ERROR" if self.codec.monitor.invalid is not None else "PROTOCOL_MISMATCH"
                self.bus.send(self.codec.tx(RIG_FAULT).encode(FAULT_CODES[code], 0))
                self.state = "FAULT"
                self.heartbeat("FAULT", force=True)
                raise ProtocolError(why)
            if self.peer_fault is not None:
                hint = (" (another protocol version or layout: --fd on both or on neither)"
                        if self.peer_fault == "PROTOCOL_MISMATCH" else "")
                raise ProtocolError(f"the controller reported fault {self.peer_fault} before the start{hint}")
            if self.peer_state == "READY":
                self.heartbeat("READY", force=True)
                self._peer_hb_time = time.monotonic()
                return
            if self.peer_state in ("SAFE_STOP", "FAULT"):
                raise ProtocolError(f"the controller's heartbeat reports {self.peer_state} before the start; "
                                    "restart the controller")
            now = time.monotonic()
            if now > end:
                raise LinkTimeout(f"no controller heartbeat on {self.bus.description} within {timeout} s; "
                                  "start 'flexlink controller --link can' on the same bus")
            self.heartbeat("READY")
            msg = self.bus.recv(min(HEARTBEAT_PERIOD, end - now))
            if msg is not None:
                self._handle(msg, -1)

    # -- the port -------------------------------------------------------------------------------
    def exchange(self, t: float, measured: np.ndarray, out: np.ndarray) -> None:
        """Send the sensors of step k, wait for its command, write it (or the held / 0 V one)."""
        k = self.k
        self._check_stop(k)
        self.k = k + 1
        if k == 0 and self.safe_stopped_at is None:
            self.state = "RUNNING"
        realtime = self.mode == "realtime"
        if realtime:
            entered = time.perf_counter()
            if k == 0:
                self.clock.start(entered + 1e-3)
            elif self._returned_at is not None:
                # what the master did since the last exchange: the FMU step (+ recording)
                self._step_cost += 0.05 * (entered - self._returned_at - self._step_cost)
            late = self.clock.wait_until(self.clock.deadline(k))
            if late > 0.5 * self.ts:
                # overrun (host stall): the rig's time slips by the lateness instead of rushing
                # through the missed deadlines with no time left for the controller
                self.overruns += 1
                self.slip += late
                self.clock.t0 += late
        if self.safe_stopped_at is None and self._controller_heartbeat_lost(time.monotonic()):
            self._safe_stop(k, "HEARTBEAT_TIMEOUT", f"no controller heartbeat for "
                            f"{time.monotonic() - self._peer_hb_time:.3f} s (timeout {self.hb_timeout} s)")
        if self.safe_stopped_at is not None:
            self.heartbeat()
            out[:] = 0.0
            return
        sv = self._sensors
        for i, v in zip(self._meas_idx, measured.tolist()):
            sv[i] = v
        low = k % self.layout.step_modulo
        mode = MODES[self.mode]
        frames = []
        try:
            for tx, plan in self._step_tx:
                frames.append(tx.encode(*[sv[p] if p >= 0 else low if p == _STEP else mode if p == _MODE
                                          else self.period_us for p in plan]))
        except ProtocolError as exc:  # the plant left the sensors' range: what firmware must do too
            self._safe_stop(k, "OUT_OF_RANGE", f"sensor value out of its DBC range at step {k} ({exc})")
            out[:] = 0.0
            return
        if k == 0 and self.layout.timebase:
            self._timebase(0)
        send = self.bus.send
        for msg in frames:
            send(msg)
        sent = time.perf_counter()
        if self._last_cmd_time is None:
            self._last_cmd_time = time.monotonic()
        # real time: the answer must come before the next deadline less the FMU step's margin, and
        # at least MIN_WINDOW Ts after the SYNC; lock-step: within the command timeout, heartbeats
        # going on meanwhile
        if realtime:
            margin = min(max(STEP_MARGIN, 2.0 * self._step_cost), 0.3 * self.ts)
            limit = max(self.clock.deadline(k + 1) - margin, sent + MIN_WINDOW * self.ts)
        else:
            limit = sent + self.command_timeout
        got = None
        recv = self.bus.recv
        while got is None and self.safe_stopped_at is None:
            remaining = limit - time.perf_counter()
            if remaining <= 0:
                break
            if not realtime:
                self._check_stop(k)
                self.heartbeat()
                # wake up when the next heartbeat is due (its 100 ms period holds during long waits)
                remaining = min(remaining, max(0.0, self._last_heartbeat + HEARTBEAT_PERIOD - time.monotonic()))
            msg = recv(remaining)
            if msg is not None:
                got = self._handle(msg, k)
        if got is not None:
            self.latency.append(time.perf_counter() - sent)
            self._last_cmd_time = time.monotonic()
            self.last_command_step = k
            self._missed_in_row = 0
            for i, j in enumerate(self._cmd_idx):
                self.held[i] = got[j]
        elif self.safe_stopped_at is None:
            self._missed(k, realtime)
        # between two steps, off the command's path: the heartbeat and the classic timebase when due
        if self.safe_stopped_at is None:
            if self.layout.timebase and time.monotonic() - self._last_timebase >= HEARTBEAT_PERIOD:
                self._timebase(k + 1)
            self.heartbeat()
        out[:] = self.held
        self._returned_at = time.perf_counter()

    def _missed(self, k: int, realtime: bool) -> None:
        """No command of step k in its window: hold the previous one, count it, trip the timeout."""
        self.misses += 1
        if len(self.missed_steps) < MISSED_STEPS_KEPT:
            self.missed_steps.append(k)
        self._missed_in_row += 1
        self.longest_miss_run = max(self.longest_miss_run, self._missed_in_row)
        self.latency.append(float("nan"))
        if not realtime:
            self._safe_stop(k, "COMMAND_TIMEOUT", f"no command within {self.command_timeout} s at step {k}")
        elif self.last_command_step is None:
            # before the first command the rig holds 0 V anyway: allow for the controller's start-up
            if time.monotonic() - self._last_cmd_time > FIRST_COMMAND_TIMEOUT:  # type: ignore[operator]
                self._safe_stop(k, "COMMAND_TIMEOUT",
                                f"no first command within {FIRST_COMMAND_TIMEOUT} s of the first SYNC")
        elif self._missed_in_row >= self.command_periods:
            self._safe_stop(k, "COMMAND_TIMEOUT",
                            f"no command for {self._missed_in_row} periods (timeout "
                            f"{self.command_periods} periods = {self.command_periods * self.ts:.6g} s) "
                            f"after step {self.last_command_step}")

    def close(self) -> None:
        """Nothing to release (the bus belongs to the caller)."""

    def timing(self) -> dict[str, Any]:
        """Deadline misses and command latency of the last run."""
        n = max(self.k, 1)
        return {
            "mode": self.mode,
            "steps": self.k,
            "deadline_misses": self.misses,
            "deadline_miss_rate": self.misses / n,
            "missed_steps": self.missed_steps,
            "longest_miss_run": self.longest_miss_run,
            "longest_miss_run_ms": self.longest_miss_run * self.ts * 1e3,
            "loop_overruns": self.overruns,
            "time_slip_s": self.slip,
            "late_commands": self.late_commands,
            "command_latency": latency_stats(self.latency),
            "command_timeout_s": self.command_timeout,
            "command_timeout_periods": self.command_periods if self.mode == "realtime" else None,
            "heartbeat_timeout_s": self.hb_timeout,
            "safe_stop_step": self.safe_stopped_at,
            "last_command_step": self.last_command_step,
        }


def __getattr__(name: str) -> Any:
    """``hil.rig.run_rig`` / ``load_rig_system`` live in `hil.rig_session` (kept importable here)."""
    if name in ("run_rig", "load_rig_system"):
        from hil import rig_session

        return getattr(rig_session, name)
    raise AttributeError(f"module 'hil.rig' has no attribute {name!r}")
