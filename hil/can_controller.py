"""The controller node on the CAN link: answers every step of the rig (or the robot) with commands.

Per step the rig sends the step frames of its layout (`hil.protocol.StepLayout`): classic CAN
``FLX_Angles`` then ``FLX_Torques`` (2-channel robot) or ``FLX_Sensors1`` (1-channel robot), CAN FD
``FLX_StepFD``; the last one is the step's SYNC. On it the controller runs
``law.step(k * Ts, measured, out)`` and sends the command of its layout (``FLX_Command`` with
``StepEcho = k mod 4096``, or ``FLX_CommandFD`` with the full k). In the classic layout the step
frames carry k mod 4096 and ``FLX_Sync`` (before step 0, then every 100 ms) the full k, ``Mode`` and
``Period``; the FD step frame carries all three. The same loop serves lock-step and real-time rigs:
the ``Mode`` only selects the default timeouts (`hil.timeouts`).

States (its heartbeat, docs/can_protocol.md "Controller state machine"): READY from the start;
RUNNING from the accepted first step (step 0 of a rig whose READY heartbeat it saw, with the law's
period and this layout); then FINISHED (the rig finished: exit 0), SAFE_STOP (a safety reaction:
0 V command, fault frame, exit 1) or FAULT (a refusal: fault frame, no command, exit 1).

Every stop sends the fault frame and the SAFE_STOP/FAULT heartbeat before it returns: a timeout
(sensor data, the rig's heartbeat), a rig fault or a stopped rig heartbeat, a restarted rig
(heartbeat READY during the session), an E2E failure (`hil.e2e_monitor`: two senders of one id), a
law exception (``INTERNAL``; its message names the law), SIGINT/SIGTERM (``SHUTDOWN``, see
`hil.node.StopSignals`) and bus errors (best effort: a bus that is gone carries nothing).

The per-step path allocates no codec objects: frames are checked and decoded into reused value lists
(`hil.protocol.FrameCodec.decode_fast`) and the command is re-encoded into one preallocated
``can.Message`` (`hil.protocol.TxFrame`).
"""

from __future__ import annotations

import logging
import time
from collections import deque
from typing import Any

import numpy as np

from hil.bus import LinkBus
from hil.errors import BusLost, FrameRejected, ProtocolError
from hil.link_report import LinkReport
from hil.node import StopSignals
from hil.pacing import gc_paused, latency_stats
from hil.protocol import (CTRL_FAULT, CTRL_HEARTBEAT, FAULT_CODES, FAULT_NAMES, HEARTBEAT_PERIOD, LAYOUT_NAMES,
                          LAYOUTS, MODES, PROTOCOL_VERSION, RIG_HEARTBEAT, SENSOR_SIGNALS, STATE_NAMES, STATES,
                          FrameCodec, channels_of, command_index, extend_step, measured_index, step_layout)
from hil.timeouts import Timeout, default_data_timeout, parse_timeout
from hil.timeouts import heartbeat_timeout as _heartbeat_timeout

logger = logging.getLogger(__name__)

LOCKSTEP_SENSOR_TIMEOUT = 2.0
LATE_SYNC_FACTOR = 1.5
"""Real time: a SYNC more than this many periods after the previous one is counted late."""


class CanController:
    """State of one controller session (see the module docstring).

    Parameters
    ----------
    law : controller.law.ControlLaw
    bus : LinkBus
    sensor_timeout : Timeout, str or float, optional
        Stale-sensor timeout (``"3p"``, ``"40ms"``, seconds); default by the rig's mode
        (`hil.timeouts.default_data_timeout`).
    start_timeout : float
        Seconds to wait for the first SYNC.
    layout : str
        ``"classic"`` (default) or ``"fd"``: the layout this controller expects and answers in.
    heartbeat_timeout : Timeout, str or float, optional
        Longest time without an accepted rig heartbeat during the session (default
        `hil.timeouts.HEARTBEAT_TIMEOUT_S`, at least the sensor timeout).
    stop : StopSignals, optional
        Checked every loop iteration: a received SIGINT/SIGTERM stops the session (``SHUTDOWN``).
    """

    def __init__(self, law: Any, bus: LinkBus, sensor_timeout: Timeout | str | float | None = None,
                 start_timeout: float = 30.0, layout: str = "classic",
                 heartbeat_timeout: Timeout | str | float | None = None, stop: StopSignals | None = None) -> None:
        self.law = law
        self.bus = bus
        if layout not in LAYOUTS:
            raise ProtocolError(f"layout {layout!r}: choose {' or '.join(LAYOUTS)}")
        self.layout_name = layout
        self.law_name = str(getattr(law, "name", type(law).__name__))
        self.codec = FrameCodec(node="Controller")
        self.report = LinkReport("controller", counts=self.codec.counts)
        self.sensor_timeout_arg = None if sensor_timeout is None else parse_timeout(sensor_timeout, "--sensor-timeout")
        self.heartbeat_timeout_arg = (None if heartbeat_timeout is None
                                      else parse_timeout(heartbeat_timeout, "--heartbeat-timeout"))
        self.start_timeout = float(start_timeout)
        self.stop = stop
        self.ts = float(law.sample_time)
        self.period_us = int(round(self.ts * 1e6))
        self._meas_idx = measured_index(law.measured)
        self._cmd_idx = command_index(law.commands)
        self.channels = channels_of(tuple(law.measured) + tuple(law.commands))
        self.layout = step_layout(layout, self.channels)
        self._cmd_tx = self.codec.tx(self.layout.command)
        self._hb_tx = self.codec.tx(CTRL_HEARTBEAT)
        self._rig_hb_id = self.codec.fast(RIG_HEARTBEAT).frame_id
        self.measured = np.zeros(len(law.measured))
        self.out = np.zeros(len(law.commands))
        self._q = [0.0, 0.0]
        self._sensors = [0.0] * len(SENSOR_SIGNALS)
        self._sensor_time: list[float | None] = [None] * len(SENSOR_SIGNALS)
        self._angles_step: int | None = None
        self._next_step: int | None = None
        self._pending: deque = deque()
        self.state = STATES["READY"]
        self._last_heartbeat = -1e9
        self._last_step: int | None = None
        self._mode: int | None = None
        self.rig_state: str | None = None
        self._rig_hb_time: float | None = None
        self.hb_timeout: float | None = None
        self.compute_us: list[float] = []
        self.stale_sensor_sets = 0
        self.steps_without_timebase = 0
        self.old_steps = 0
        self.late_syncs = 0
        self.max_sync_gap = 0.0
        self.report.extra.update({"layout": layout, "protocol_version": PROTOCOL_VERSION,
                                  "bus": getattr(bus, "description", ""), "law": self.law_name})

    # -- sending --------------------------------------------------------------------------------
    def _heartbeat(self, now: float, force: bool = False) -> None:
        """The heartbeat when due, on a 100 ms grid (a late one does not delay the next ones)."""
        if force or now - self._last_heartbeat >= HEARTBEAT_PERIOD:
            late = now - self._last_heartbeat - HEARTBEAT_PERIOD
            self._last_heartbeat = now - late if 0.0 < late < HEARTBEAT_PERIOD and not force else now
            self.bus.send(self._hb_tx.encode(self.state, min(self.codec.counts.total, 65535), PROTOCOL_VERSION,
                                             LAYOUTS[self.layout_name]))

    def _command(self, q: np.ndarray, step: int) -> None:
        qq = self._q
        qq[0] = qq[1] = 0.0
        for j, v in zip(self._cmd_idx, q.tolist()):
            qq[j] = v
        self.bus.send(self._cmd_tx.encode(step % self.layout.step_modulo, qq[0], qq[1]))

    def _safe_stop(self, code: str, reason: str, state: str = "SAFE_STOP") -> LinkReport:
        """Stop: the 0 V command (SAFE_STOP only: a refusal commands nothing), the fault frame and
        the heartbeat of ``state``; returns the report."""
        step = 0 if self._last_step is None else self._last_step + 1
        logger.error("controller safe stop (%s): %s", code, reason)
        self.state = STATES[state]
        try:
            if state == "SAFE_STOP":
                self._command(np.zeros(len(self.out)), step)
            self.bus.send(self.codec.tx(CTRL_FAULT).encode(FAULT_CODES[code], step & 0xFFFFFFFF))
            self._heartbeat(time.monotonic(), force=True)
        except BusLost as exc:
            reason += f" (and the fault frame could not be sent: {exc})"
        return self._finish(False, code, reason)

    def _finish(self, ok: bool, code: str, reason: str) -> LinkReport:
        r = self.report
        r.ok, r.code, r.reason = ok, code, reason
        r.extra["state"] = STATE_NAMES[self.state]
        r.extra["compute"] = latency_stats(np.asarray(self.compute_us) * 1e-6)
        r.extra["stale_sensor_sets"] = self.stale_sensor_sets
        r.extra["steps_without_timebase"] = self.steps_without_timebase
        r.extra["old_steps_ignored"] = self.old_steps
        r.extra["late_syncs"] = self.late_syncs
        r.extra["max_sync_gap_ms"] = self.max_sync_gap * 1e3
        r.extra["heartbeat_timeout_s"] = self.hb_timeout
        if self.late_syncs:
            logger.warning("%d late SYNCs (more than %.1f periods after the previous one; longest gap %.1f ms)",
                           self.late_syncs, LATE_SYNC_FACTOR, self.max_sync_gap * 1e3)
        return r

    # -- checks ---------------------------------------------------------------------------------
    def _layout_mismatch(self, frame: Any) -> str | None:
        """Why a step, sensor or timebase frame does not fit this controller (None: it does)."""
        if frame.layout != self.layout_name:
            return (f"the rig sends {frame.name} ({frame.layout} layout) but this controller runs the "
                    f"{self.layout_name} layout: give both the same (--fd on both or on neither)")
        if frame.role == "step" and frame.layout == "classic" and frame.channels < self.channels:
            needs = [n for n in self.law.measured if n in ("theta2", "Gamma2")] or ["channel 2"]
            return (f"the rig sends one channel per step ({frame.name}) but control law {self.law_name} "
                    f"measures {', '.join(needs)}: wrong robot?")
        return None

    def _start(self, mode_value: int, step: int, period: int) -> tuple[float | None, LinkReport | None]:
        """The session's first timebase or step frame: (sensor timeout, None) or (None, refusal)."""
        if period != self.period_us:
            return None, self._period_mismatch(period)
        if step != 0:
            return None, self._safe_stop(
                "PROTOCOL_MISMATCH", f"the rig is at step {step}: a controller joins a session at step 0 only "
                "(start the controller first, then the rig; after a controller restart, restart the rig too)",
                "FAULT")
        if self.rig_state is None:
            return None, self._safe_stop(
                "PROTOCOL_MISMATCH", "step 0 came before any rig heartbeat: the rig must send its READY heartbeat "
                "before step 0 (docs/can_protocol.md, START-1)", "FAULT")
        mode = "realtime" if int(mode_value) == MODES["realtime"] else "lockstep"
        given = self.sensor_timeout_arg
        timeout = (given or default_data_timeout(mode, self.ts)).in_seconds(self.ts)
        self.hb_timeout = _heartbeat_timeout(self.heartbeat_timeout_arg, timeout, self.ts)
        self._mode = int(mode_value)
        self.report.extra["mode"] = mode
        self.report.extra["sensor_timeout_s"] = timeout
        self.state = STATES["RUNNING"]
        logger.info("rig started (%s, Ts = %g s, %s layout); sensor timeout %g s, heartbeat timeout %g s", mode,
                    self.ts, self.layout_name, timeout, self.hb_timeout)
        return timeout, None

    def _period_mismatch(self, period_us: int, running: bool = False) -> LinkReport:
        """Refuse (before the session: FAULT, no command) or stop (``running``: SAFE_STOP, 0 V) on a
        rig period other than the law's."""
        return self._safe_stop("SAMPLE_TIME_MISMATCH",
                               f"the rig samples every {period_us} us but control law {self.law_name} was designed "
                               f"for Ts = {self.period_us} us; use the same period (--sample-time on the controller "
                               "or the system's step_size)", "SAFE_STOP" if running else "FAULT")

    def _rig_heartbeat_lost(self, now: float) -> bool:
        """True when no rig heartbeat was accepted for the heartbeat timeout, judged after reading
        every frame already queued (a stall of this process does not trip it)."""
        if self.hb_timeout is None or self._rig_hb_time is None or now - self._rig_hb_time <= self.hb_timeout:
            return False
        recv = self.bus.recv
        while True:
            msg = recv(0.0)
            if msg is None:
                break
            self._pending.append(msg)
            if msg.arbitration_id == self._rig_hb_id:
                return False  # a heartbeat was waiting: judged again once it is decoded
        return True

    # -- main loop ------------------------------------------------------------------------------
    def run(self) -> LinkReport:
        """Serve until the rig finishes, a safety reaction, or the bus is lost."""
        try:
            with gc_paused():
                return self._run()
        except BusLost as exc:
            logger.error("%s", exc)
            return self._safe_stop("INTERNAL", f"bus lost: {exc}")

    def _run(self) -> LinkReport:  # noqa: C901 - one flat loop on purpose (the per-step path)
        started = time.monotonic()
        timeout: float | None = None
        last_sync = started
        law_step = self.law.step
        decode = self.codec.decode_fast
        recv = self.bus.recv
        pending = self._pending
        monitor = self.codec.monitor
        monotonic, perf = time.monotonic, time.perf_counter
        sensors, sensor_time = self._sensors, self._sensor_time
        needed = sorted(set(self._meas_idx))
        m = self.measured
        meas_idx = list(enumerate(self._meas_idx))
        fd = self.layout_name == "fd"
        stop = self.stop
        late_gap = LATE_SYNC_FACTOR * self.ts
        self.law.reset()  # before READY: a law's reset may be slow, the first SYNC must not wait for it
        self._heartbeat(started, force=True)
        while True:
            if stop is not None and stop.received is not None:
                return self._safe_stop("SHUTDOWN", f"{stop.received} received: controller stopped")
            now = monotonic()
            if now - self._last_heartbeat >= HEARTBEAT_PERIOD:
                self._heartbeat(now)
            if pending:
                msg = pending.popleft()
            else:
                # wake up when the next heartbeat is due (its 100 ms period holds while no frame comes)
                wait = max(0.0, min(HEARTBEAT_PERIOD, self._last_heartbeat + HEARTBEAT_PERIOD - now))
                if timeout is not None:
                    wait = max(0.0, min(wait, timeout - (now - last_sync)))
                msg = recv(wait)
            if msg is None:
                # timeouts are judged only when nothing is pending: after a host stall that froze
                # this process the queued frames of a live rig are read first
                now = monotonic()
                if timeout is None and now - started > self.start_timeout:
                    return self._finish(False, "SENSOR_TIMEOUT",
                                        f"no SYNC from the rig within {self.start_timeout} s (rig not running, "
                                        "wrong bus or channel?)")
                if timeout is not None and now - last_sync > timeout:
                    return self._safe_stop("SENSOR_TIMEOUT",
                                           f"no SYNC from the rig for {now - last_sync:.3f} s (timeout {timeout} s) "
                                           f"after step {self._last_step}: rig stopped or died")
                if self.hb_timeout is not None and now - self._rig_hb_time > self.hb_timeout:  # type: ignore[operator]
                    return self._safe_stop("HEARTBEAT_TIMEOUT", f"no rig heartbeat for {now - self._rig_hb_time:.3f}"
                                           f" s (timeout {self.hb_timeout} s) after step {self._last_step}")
                continue
            now = monotonic()
            try:
                frame = decode(msg, now)
            except FrameRejected as exc:
                logger.warning("rejected: %s", exc)
                if monitor.invalid is not None:
                    return self._safe_stop("E2E_ERROR", monitor.invalid_reason,
                                           "SAFE_STOP" if timeout is not None else "FAULT")
                continue
            if frame is None:
                continue
            role = frame.role
            v = frame.values
            if role == "step":
                if frame.layout != self.layout_name or frame.channels < self.channels:
                    return self._safe_stop("PROTOCOL_MISMATCH", self._layout_mismatch(frame) or "", "FAULT")
                idx = frame.index
                if fd:
                    step = v[idx["Step"]]
                    if timeout is None:
                        timeout, refused = self._start(v[idx["Mode"]], step, int(v[idx["Period"]]))
                        if refused is not None:
                            return refused
                        last_sync = now
                    elif v[idx["Period"]] != self.period_us:
                        return self._period_mismatch(int(v[idx["Period"]]), running=True)
                    elif v[idx["Mode"]] != self._mode:
                        return self._safe_stop("PROTOCOL_MISMATCH", f"the rig changed Mode to {int(v[idx['Mode']])} "
                                               f"at step {step}: Mode is fixed for a session")
                else:
                    if self._next_step is None:  # no timebase yet (the rig sends it before step 0)
                        self.steps_without_timebase += 1
                        continue
                    low = v[idx["Step"]]
                    step = extend_step(self._next_step, low)
                    if step is None:
                        self.old_steps += 1
                        logger.warning("step frame %d (mod 4096) behind step %s: ignored", low, self._next_step)
                        continue
                if self._last_step is not None and step <= self._last_step:
                    self.old_steps += 1
                    logger.warning("SYNC step %d after %d ignored", step, self._last_step)
                    continue
                if self._rig_hb_time is not None and self.hb_timeout is not None \
                        and now - self._rig_hb_time > self.hb_timeout and self._rig_heartbeat_lost(now):
                    return self._safe_stop("HEARTBEAT_TIMEOUT", f"no rig heartbeat for {now - self._rig_hb_time:.3f}"
                                           f" s (timeout {self.hb_timeout} s) while its steps go on, at step {step}")
                gap = now - last_sync
                if gap > late_gap and self._last_step is not None and self._mode == MODES["realtime"]:
                    self.late_syncs += 1
                    if gap > self.max_sync_gap:
                        self.max_sync_gap = gap
                last_sync = now
                self._next_step = step + 1
                for pos, i in frame.sensor_map:
                    sensors[i] = v[pos]
                    sensor_time[i] = now
                for i in needed:
                    t_s = sensor_time[i]
                    if t_s is None or now - t_s > timeout:  # type: ignore[operator]
                        age = "never received" if t_s is None else f"{now - t_s:.3f} s old"
                        return self._safe_stop("SENSOR_TIMEOUT",
                                               f"{self._frame_of(frame, i)} at SYNC {step}: {age} (timeout {timeout} s)")
                if frame.channels == 2 and not fd and self._angles_step != v[idx["Step"]]:
                    self.stale_sensor_sets += 1  # served with the newest (fresh enough) angles of an older step
                for j, i in meas_idx:
                    m[j] = sensors[i]
                t0 = perf()
                try:
                    law_step(step * self.ts, m, self.out)
                except Exception as exc:  # noqa: BLE001 - any failure of the law: 0 V, INTERNAL, its message
                    return self._safe_stop("INTERNAL", f"control law {self.law_name} failed at step {step} "
                                           f"(t = {step * self.ts:.6g} s): {type(exc).__name__}: {exc}")
                self.compute_us.append((perf() - t0) * 1e6)
                try:
                    self._command(self.out, step)
                except ProtocolError as exc:
                    return self._safe_stop("OUT_OF_RANGE", f"control law {self.law_name}: command of step {step} "
                                           f"not sendable: {exc}")
                self._last_step = step
                self.report.steps += 1
            elif role == "sensors":
                if frame.layout != self.layout_name:
                    return self._safe_stop("PROTOCOL_MISMATCH", self._layout_mismatch(frame) or "", "FAULT")
                for pos, i in frame.sensor_map:
                    sensors[i] = v[pos]
                    sensor_time[i] = now
                self._angles_step = v[frame.index["Step"]]
            elif role == "timebase":
                if fd:
                    return self._safe_stop("PROTOCOL_MISMATCH", self._layout_mismatch(frame) or "", "FAULT")
                period, step, mode = int(frame.get("Period")), int(frame.get("Step")), int(frame.get("Mode"))
                if timeout is None:
                    timeout, refused = self._start(mode, step, period)
                    if refused is not None:
                        return refused
                    last_sync = now
                elif period != self.period_us:
                    return self._period_mismatch(period, running=True)
                elif mode != self._mode:
                    return self._safe_stop("PROTOCOL_MISMATCH", f"the rig changed Mode to {mode} at step {step}: "
                                           "Mode is fixed for a session")
                if self._last_step is None or step > self._last_step:
                    if self._next_step is not None and step != self._next_step:
                        logger.warning("timebase announces step %d, expected %d: re-based", step, self._next_step)
                    self._next_step = step
            elif role == "fault":
                code = FAULT_NAMES.get(int(frame.get("Code")), str(frame.get("Code")))
                return self._safe_stop("PEER_FAULT", f"the rig reported fault {code} at step "
                                                     f"{int(frame.get('Step'))}")
            elif frame.name == RIG_HEARTBEAT:
                version, layout = int(frame.get("Version")), int(frame.get("Layout"))
                if version != PROTOCOL_VERSION:
                    return self._safe_stop("PROTOCOL_MISMATCH",
                                           f"the rig speaks protocol version {version}, this controller version "
                                           f"{PROTOCOL_VERSION}: update the older side", "FAULT")
                if layout != LAYOUTS[self.layout_name]:
                    return self._safe_stop("PROTOCOL_MISMATCH",
                                           f"the rig runs the {LAYOUT_NAMES.get(layout, layout)} layout, this "
                                           f"controller the {self.layout_name} layout: give both the same (--fd on "
                                           "both or on neither)", "FAULT")
                state = STATE_NAMES.get(int(frame.get("State")), "?")
                self.rig_state = state
                self._rig_hb_time = now
                if timeout is None:
                    if state == "RUNNING":
                        return self._safe_stop(
                            "PROTOCOL_MISMATCH", "the rig is RUNNING a session this controller did not see start: a "
                            "controller joins a session at step 0 only (restart the rig)", "FAULT")
                    continue
                if state == "FINISHED":
                    self.state = STATES["FINISHED"]
                    self._heartbeat(now, force=True)
                    return self._finish(True, "NONE", f"rig finished after {self.report.steps} steps")
                if state in ("SAFE_STOP", "FAULT"):
                    return self._safe_stop("PEER_FAULT", f"rig heartbeat reports {state}")
                if state in ("INIT", "READY"):
                    return self._safe_stop("PEER_FAULT", f"the rig restarted (heartbeat {state} after step "
                                                         f"{self._last_step}): its session is lost")

    def _frame_of(self, step_frame: Any, index: int) -> str:
        """The frame of ``step_frame``'s layout that carries sensor ``index``."""
        layout = step_layout(step_frame.layout, step_frame.channels)
        sig = SENSOR_SIGNALS[index]
        for name in layout.rig_frames:
            if sig in self.codec.fast(name).signals:
                return name
        return sig


def run_can_controller(law: Any, bus: LinkBus, sensor_timeout: Timeout | str | float | None = None,
                       start_timeout: float = 30.0, layout: str = "classic",
                       heartbeat_timeout: Timeout | str | float | None = None) -> LinkReport:
    """Run one controller session on ``bus`` (see `CanController`), stopping cleanly on SIGINT /
    SIGTERM (fault frame ``SHUTDOWN``) when called from the main thread."""
    with StopSignals() as stop:
        return CanController(law, bus, sensor_timeout=sensor_timeout, start_timeout=start_timeout, layout=layout,
                             heartbeat_timeout=heartbeat_timeout, stop=stop).run()
