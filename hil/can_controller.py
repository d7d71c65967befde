"""The controller node on the CAN link: answers every step of the rig (or the robot) with commands.

Per step the rig sends the step frames of its layout (`hil.protocol.StepLayout`): classic CAN
``FLX_Angles`` then ``FLX_Torques`` (2-channel robot) or ``FLX_Sensors1`` (1-channel robot), CAN FD
``FLX_StepFD``; the last one is the step's SYNC. On it the controller runs
``law.step(k * Ts, measured, out)`` and sends the command of its layout (``FLX_Command`` with
``StepEcho = k mod 4096``, or ``FLX_CommandFD`` with the full k). In the classic layout the step
frames carry k mod 4096 and ``FLX_Sync`` (before step 0, then every 100 ms) the full k, ``Mode`` and
``Period``; the FD step frame carries all three. The same loop serves lock-step and real-time rigs:
the ``Mode`` only selects the default stale-sensor timeout (3 Ts in real time, 2 s in lock-step,
where the rig's own speed is not bounded).

The per-step path allocates no codec objects: frames are checked and decoded into reused value lists
(`hil.protocol.FrameCodec.decode_fast`) and the command is re-encoded into one preallocated
``can.Message`` (`hil.protocol.TxFrame`).

Safety (``docs/can_protocol.md``):

* a rejected frame (length, CRC, counter, range: `hil.protocol.FrameCodec`) is counted and never
  acted on;
* sensor frames older than the timeout, or no SYNC for the timeout -> the controller sends 0 V,
  ``FLX_CtrlFault(SENSOR_TIMEOUT)``, heartbeat ``SAFE_STOP``, and the session ends not ok;
* a period different from the law's Ts -> ``SAMPLE_TIME_MISMATCH``, no command sent;
* a rig of another protocol version or layout, or one that sends fewer channels than the law
  measures -> ``PROTOCOL_MISMATCH``, no command sent;
* a rig fault frame -> 0 V, session ends not ok (``PEER_FAULT``); rig heartbeat ``FINISHED`` ->
  the session ends ok;
* the bus lost (`BusLost`) -> the session ends not ok (nothing can be sent any more).
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from hil.bus import LinkBus
from hil.errors import BusLost, FrameRejected, ProtocolError
from hil.link_report import LinkReport
from hil.pacing import gc_paused, latency_stats
from hil.protocol import (CTRL_FAULT, CTRL_HEARTBEAT, FAULT_CODES, FAULT_NAMES, HEARTBEAT_PERIOD, LAYOUT_NAMES,
                          LAYOUTS, MODES, PROTOCOL_VERSION, RIG_HEARTBEAT, SENSOR_SIGNALS, STATE_NAMES, STATES,
                          FrameCodec, channels_of, command_index, extend_step, measured_index, step_layout)

logger = logging.getLogger(__name__)

LOCKSTEP_SENSOR_TIMEOUT = 2.0


class CanController:
    """State of one controller session (see the module docstring).

    Parameters
    ----------
    law : controller.law.ControlLaw
    bus : LinkBus
    sensor_timeout : float, optional
        Stale-sensor timeout [s]; default by the rig's mode.
    start_timeout : float
        Seconds to wait for the first SYNC.
    layout : str
        ``"classic"`` (default) or ``"fd"``: the layout this controller expects and answers in.
    """

    def __init__(self, law: Any, bus: LinkBus, sensor_timeout: float | None = None,
                 start_timeout: float = 30.0, layout: str = "classic") -> None:
        self.law = law
        self.bus = bus
        if layout not in LAYOUTS:
            raise ProtocolError(f"layout {layout!r}: choose {' or '.join(LAYOUTS)}")
        self.layout_name = layout
        self.codec = FrameCodec(node="Controller")
        self.report = LinkReport("controller", counts=self.codec.counts)
        self.sensor_timeout_arg = sensor_timeout
        self.start_timeout = float(start_timeout)
        self.ts = float(law.sample_time)
        self.period_us = int(round(self.ts * 1e6))
        self._meas_idx = measured_index(law.measured)
        self._cmd_idx = command_index(law.commands)
        self.channels = channels_of(tuple(law.measured) + tuple(law.commands))
        self.layout = step_layout(layout, self.channels)
        self._cmd_tx = self.codec.tx(self.layout.command)
        self._hb_tx = self.codec.tx(CTRL_HEARTBEAT)
        self.measured = np.zeros(len(law.measured))
        self.out = np.zeros(len(law.commands))
        self._q = [0.0, 0.0]
        self._sensors = [0.0] * len(SENSOR_SIGNALS)
        self._sensor_time: list[float | None] = [None] * len(SENSOR_SIGNALS)
        self._angles_step: int | None = None
        self._next_step: int | None = None
        self.state = STATES["READY"]
        self._last_heartbeat = -1e9
        self._last_step: int | None = None
        self.compute_us: list[float] = []
        self.stale_sensor_sets = 0
        self.steps_without_timebase = 0
        self.old_steps = 0
        self.report.extra.update({"layout": layout, "protocol_version": PROTOCOL_VERSION,
                                  "bus": getattr(bus, "description", "")})

    # -- sending --------------------------------------------------------------------------------
    def _heartbeat(self, now: float, force: bool = False) -> None:
        if force or now - self._last_heartbeat >= HEARTBEAT_PERIOD:
            self._last_heartbeat = now
            self.bus.send(self._hb_tx.encode(self.state, min(self.codec.counts.total, 65535), PROTOCOL_VERSION,
                                             LAYOUTS[self.layout_name]))

    def _command(self, q: np.ndarray, step: int) -> None:
        qq = self._q
        qq[0] = qq[1] = 0.0
        for j, v in zip(self._cmd_idx, q.tolist()):
            qq[j] = v
        self.bus.send(self._cmd_tx.encode(step % self.layout.step_modulo, qq[0], qq[1]))

    def _safe_stop(self, code: str, reason: str, state: str = "SAFE_STOP") -> LinkReport:
        step = 0 if self._last_step is None else self._last_step + 1
        logger.error("controller safe stop (%s): %s", code, reason)
        self.state = STATES[state]
        try:
            self._command(np.zeros(len(self.out)), step)
            self.bus.send(self.codec.tx(CTRL_FAULT).encode(FAULT_CODES[code], step & 0xFFFFFFFF))
            self._heartbeat(time.monotonic(), force=True)
        except BusLost as exc:
            reason += f" (and the 0 V command could not be sent: {exc})"
        return self._finish(False, code, reason)

    def _finish(self, ok: bool, code: str, reason: str) -> LinkReport:
        r = self.report
        r.ok, r.code, r.reason = ok, code, reason
        r.extra["compute"] = latency_stats(np.asarray(self.compute_us) * 1e-6)
        r.extra["law"] = getattr(self.law, "name", type(self.law).__name__)
        r.extra["stale_sensor_sets"] = self.stale_sensor_sets
        r.extra["steps_without_timebase"] = self.steps_without_timebase
        r.extra["old_steps_ignored"] = self.old_steps
        return r

    # -- checks ---------------------------------------------------------------------------------
    def _layout_mismatch(self, frame: Any) -> str | None:
        """Why a step, sensor or timebase frame does not fit this controller (None: it does)."""
        if frame.layout != self.layout_name:
            return (f"the rig sends {frame.name} ({frame.layout} layout) but this controller runs the "
                    f"{self.layout_name} layout: give both the same (--fd on both or on neither)")
        if frame.role == "step" and frame.layout == "classic" and frame.channels < self.channels:
            needs = [n for n in self.law.measured if n in ("theta2", "Gamma2")] or ["channel 2"]
            return (f"the rig sends one channel per step ({frame.name}) but control law "
                    f"{getattr(self.law, 'name', '')} measures {', '.join(needs)}: wrong robot?")
        return None

    def _start(self, mode_value: int, step: int) -> float:
        mode = "realtime" if int(mode_value) == MODES["realtime"] else "lockstep"
        timeout = (self.sensor_timeout_arg if self.sensor_timeout_arg is not None
                   else 3 * self.ts if mode == "realtime" else LOCKSTEP_SENSOR_TIMEOUT)
        self.report.extra["mode"] = mode
        self.report.extra["sensor_timeout_s"] = timeout
        self.state = STATES["RUNNING"]
        logger.info("rig started (%s, Ts = %g s, %s layout) at step %d", mode, self.ts, self.layout_name, step)
        return timeout

    def _period_mismatch(self, period_us: int) -> LinkReport:
        return self._safe_stop("SAMPLE_TIME_MISMATCH",
                               f"the rig samples every {period_us} us but control law "
                               f"{getattr(self.law, 'name', '')} was designed for Ts = {self.period_us} us; "
                               "use the same period", "FAULT")

    # -- main loop ------------------------------------------------------------------------------
    def run(self) -> LinkReport:
        """Serve until the rig finishes, a safety reaction, or the bus is lost."""
        try:
            with gc_paused():
                return self._run()
        except BusLost as exc:
            logger.error("%s", exc)
            return self._finish(False, "NONE", f"bus lost: {exc}")

    def _run(self) -> LinkReport:  # noqa: C901 - one flat loop on purpose (the per-step path)
        started = time.monotonic()
        timeout: float | None = None
        last_sync = started
        law_step = self.law.step
        decode = self.codec.decode_fast
        recv = self.bus.recv
        monotonic, perf = time.monotonic, time.perf_counter
        sensors, sensor_time = self._sensors, self._sensor_time
        needed = sorted(set(self._meas_idx))
        m = self.measured
        meas_idx = list(enumerate(self._meas_idx))
        fd = self.layout_name == "fd"
        self.law.reset()  # before READY: a law's reset may be slow, the first SYNC must not wait for it
        self._heartbeat(started, force=True)
        while True:
            now = monotonic()
            if now - self._last_heartbeat >= HEARTBEAT_PERIOD:
                self._heartbeat(now)
            if timeout is None:
                wait = HEARTBEAT_PERIOD
            else:
                wait = max(0.0, min(HEARTBEAT_PERIOD, timeout - (now - last_sync)))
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
                continue
            now = monotonic()
            try:
                frame = decode(msg, now)
            except FrameRejected as exc:
                logger.warning("rejected: %s", exc)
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
                    if v[idx["Period"]] != self.period_us:
                        return self._period_mismatch(int(v[idx["Period"]]))
                    step = v[idx["Step"]]
                    if timeout is None:
                        timeout = self._start(v[idx["Mode"]], step)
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
                law_step(step * self.ts, m, self.out)
                self.compute_us.append((perf() - t0) * 1e6)
                try:
                    self._command(self.out, step)
                except ProtocolError as exc:
                    return self._safe_stop("OUT_OF_RANGE", f"command of step {step} not sendable: {exc}")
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
                period, step = frame.get("Period"), frame.get("Step")
                if period != self.period_us:
                    return self._period_mismatch(int(period))
                if timeout is None:
                    timeout = self._start(frame.get("Mode"), step)
                    last_sync = now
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
                if state == "FINISHED":
                    self.state = STATES["FINISHED"]
                    self._heartbeat(now, force=True)
                    return self._finish(True, "NONE", f"rig finished after {self.report.steps} steps")
                if state in ("SAFE_STOP", "FAULT") and timeout is not None:
                    return self._safe_stop("PEER_FAULT", f"rig heartbeat reports {state}")

    def _frame_of(self, step_frame: Any, index: int) -> str:
        """The frame of ``step_frame``'s layout that carries sensor ``index``."""
        layout = step_layout(step_frame.layout, step_frame.channels)
        sig = SENSOR_SIGNALS[index]
        for name in layout.rig_frames:
            if sig in self.codec.fast(name).signals:
                return name
        return sig


def run_can_controller(law: Any, bus: LinkBus, sensor_timeout: float | None = None,
                       start_timeout: float = 30.0, layout: str = "classic") -> LinkReport:
    """Run one controller session on ``bus`` (see `CanController`)."""
    return CanController(law, bus, sensor_timeout=sensor_timeout, start_timeout=start_timeout,
                         layout=layout).run()
