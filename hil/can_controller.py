"""The controller node on the CAN link: answers every SYNC of the rig (or the robot) with commands.

Per step the rig sends ``FLX_Angles``, ``FLX_Torques`` and then ``FLX_Sync(Step = k)``; on the SYNC
the controller runs ``law.step(k * Ts, measured, out)`` and sends ``FLX_Command`` with
``StepEcho = k mod 256``. The same loop serves lock-step and real-time rigs: the SYNC's ``Mode``
only selects the default stale-sensor timeout (3 Ts in real time, 2 s in lock-step, where the
rig's own speed is not bounded).

Safety (``docs/can_protocol.md``):

* a rejected frame (length, CRC, counter, range: `hil.protocol.FrameCodec`) is counted and never
  acted on;
* sensor frames older than the timeout, or no SYNC for the timeout -> the controller sends 0 V,
  ``FLX_CtrlFault(SENSOR_TIMEOUT)``, heartbeat ``SAFE_STOP``, and the session ends not ok;
* a SYNC period different from the law's Ts -> ``SAMPLE_TIME_MISMATCH``, no command sent;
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
from hil.protocol import (ANGLES, COMMAND, CTRL_FAULT, CTRL_HEARTBEAT, FAULT_CODES, FAULT_NAMES,
                          HEARTBEAT_PERIOD, MODES, RIG_FAULT, RIG_HEARTBEAT, STATE_NAMES, STATES, SYNC,
                          TORQUES, FrameCodec, command_slots, measured_slots)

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
    """

    def __init__(self, law: Any, bus: LinkBus, sensor_timeout: float | None = None,
                 start_timeout: float = 30.0) -> None:
        self.law = law
        self.bus = bus
        self.codec = FrameCodec(node="Controller")
        self.report = LinkReport("controller", counts=self.codec.counts)
        self.sensor_timeout_arg = sensor_timeout
        self.start_timeout = float(start_timeout)
        self.ts = float(law.sample_time)
        self.period_us = int(round(self.ts * 1e6))
        self._meas_slots = measured_slots(law.measured)
        self._cmd_slots = command_slots(law.commands)
        self.measured = np.zeros(len(law.measured))
        self.out = np.zeros(len(law.commands))
        self._sensors: dict[str, dict[str, float]] = {}
        self._sensor_time: dict[str, float] = {}
        self.state = STATES["READY"]
        self._last_heartbeat = -1e9
        self._last_step: int | None = None
        self.compute_us: list[float] = []

    # -- sending --------------------------------------------------------------------------------
    def _send(self, name: str, values: dict[str, float]) -> None:
        self.bus.send(self.codec.encode(name, values))

    def _heartbeat(self, now: float, force: bool = False) -> None:
        if force or now - self._last_heartbeat >= HEARTBEAT_PERIOD:
            self._last_heartbeat = now
            self._send(CTRL_HEARTBEAT, {"State": self.state, "Rejected": min(self.codec.counts.total, 65535)})

    def _command(self, q: np.ndarray, step: int) -> None:
        values = {"Q1": 0.0, "Q2": 0.0, "StepEcho": step & 0xFF}
        for sig, v in zip(self._cmd_slots, q):
            values[sig] = float(v)
        self._send(COMMAND, values)

    def _safe_stop(self, code: str, reason: str, state: str = "SAFE_STOP") -> LinkReport:
        step = 0 if self._last_step is None else self._last_step + 1
        logger.error("controller safe stop (%s): %s", code, reason)
        self.state = STATES[state]
        try:
            self._command(np.zeros(len(self.out)), step)
            self._send(CTRL_FAULT, {"Code": FAULT_CODES[code], "Step": step & 0xFFFFFFFF})
            self._heartbeat(time.monotonic(), force=True)
        except BusLost as exc:
            reason += f" (and the 0 V command could not be sent: {exc})"
        return self._finish(False, code, reason)

    def _finish(self, ok: bool, code: str, reason: str) -> LinkReport:
        r = self.report
        r.ok, r.code, r.reason = ok, code, reason
        r.extra["compute"] = latency_stats(np.asarray(self.compute_us) * 1e-6)
        r.extra["law"] = getattr(self.law, "name", type(self.law).__name__)
        return r

    # -- main loop ------------------------------------------------------------------------------
    def run(self) -> LinkReport:
        """Serve until the rig finishes, a safety reaction, or the bus is lost."""
        try:
            with gc_paused():
                return self._run()
        except BusLost as exc:
            logger.error("%s", exc)
            return self._finish(False, "NONE", f"bus lost: {exc}")

    def _run(self) -> LinkReport:
        started = time.monotonic()
        timeout: float | None = None
        last_sync = started
        law_step = self.law.step
        self.law.reset()  # before READY: a law's reset may be slow, the first SYNC must not wait for it
        self._heartbeat(started, force=True)
        while True:
            now = time.monotonic()
            self._heartbeat(now)
            if timeout is None:
                wait = HEARTBEAT_PERIOD
            else:
                wait = max(0.0, min(HEARTBEAT_PERIOD, timeout - (now - last_sync)))
            msg = self.bus.recv(wait)
            if msg is None:
                # timeouts are judged only when nothing is pending: after a host stall that froze
                # this process the queued frames of a live rig are read first
                now = time.monotonic()
                if timeout is None and now - started > self.start_timeout:
                    return self._finish(False, "SENSOR_TIMEOUT",
                                        f"no SYNC from the rig within {self.start_timeout} s (rig not running, "
                                        "wrong bus or channel?)")
                if timeout is not None and now - last_sync > timeout:
                    return self._safe_stop("SENSOR_TIMEOUT",
                                           f"no SYNC from the rig for {now - last_sync:.3f} s (timeout {timeout} s) "
                                           f"after step {self._last_step}: rig stopped or died")
                continue
            now = time.monotonic()
            try:
                frame = self.codec.decode(msg, now=now)
            except FrameRejected as exc:
                logger.warning("rejected: %s", exc)
                continue
            if frame is None:
                continue
            name = frame.name
            if name in (ANGLES, TORQUES):
                self._sensors[name] = frame.values
                self._sensor_time[name] = now
            elif name == SYNC:
                v = frame.values
                if int(v["Period"]) != self.period_us:
                    return self._safe_stop("SAMPLE_TIME_MISMATCH",
                                           f"the rig samples every {int(v['Period'])} us but control law "
                                           f"{self.report.extra.get('law', '')} was designed for Ts = "
                                           f"{self.period_us} us; use the same period", "FAULT")
                step = int(v["Step"])
                if timeout is None:
                    mode = "realtime" if int(v["Mode"]) == MODES["realtime"] else "lockstep"
                    timeout = (self.sensor_timeout_arg if self.sensor_timeout_arg is not None
                               else 3 * self.ts if mode == "realtime" else LOCKSTEP_SENSOR_TIMEOUT)
                    self.report.extra["mode"] = mode
                    self.report.extra["sensor_timeout_s"] = timeout
                    self.state = STATES["RUNNING"]
                    logger.info("rig started (%s, Ts = %g s) at step %d", mode, self.ts, step)
                elif self._last_step is not None and step <= self._last_step:
                    logger.warning("SYNC step %d after %d ignored", step, self._last_step)
                    continue
                last_sync = now
                for fname in (ANGLES, TORQUES):
                    t_s = self._sensor_time.get(fname)
                    if t_s is None or now - t_s > timeout:
                        age = "never received" if t_s is None else f"{now - t_s:.3f} s old"
                        return self._safe_stop("SENSOR_TIMEOUT",
                                               f"{fname} at SYNC {step}: {age} (timeout {timeout} s)")
                m = self.measured
                for i, (fname, sig) in enumerate(self._meas_slots):
                    m[i] = self._sensors[fname][sig]
                t0 = time.perf_counter()
                law_step(step * self.ts, m, self.out)
                self.compute_us.append((time.perf_counter() - t0) * 1e6)
                try:
                    self._command(self.out, step)
                except ProtocolError as exc:
                    return self._safe_stop("OUT_OF_RANGE", f"command of step {step} not sendable: {exc}")
                self._last_step = step
                self.report.steps += 1
            elif name == RIG_FAULT:
                code = FAULT_NAMES.get(int(frame.values["Code"]), str(frame.values["Code"]))
                return self._safe_stop("PEER_FAULT", f"the rig reported fault {code} at step "
                                                     f"{int(frame.values['Step'])}")
            elif name == RIG_HEARTBEAT:
                state = STATE_NAMES.get(int(frame.values["State"]), "?")
                if state == "FINISHED":
                    self.state = STATES["FINISHED"]
                    self._heartbeat(now, force=True)
                    return self._finish(True, "NONE", f"rig finished after {self.report.steps} steps")
                if state in ("SAFE_STOP", "FAULT") and timeout is not None:
                    return self._safe_stop("PEER_FAULT", f"rig heartbeat reports {state}")


def run_can_controller(law: Any, bus: LinkBus, sensor_timeout: float | None = None,
                       start_timeout: float = 30.0) -> LinkReport:
    """Run one controller session on ``bus`` (see `CanController`)."""
    return CanController(law, bus, sensor_timeout=sensor_timeout, start_timeout=start_timeout).run()
