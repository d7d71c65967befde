"""The virtual rig: the FMU co-simulation of a robot behind the flexlink CAN protocol.

`CanRigPort` is the master's controller port (`cosim.port.ControllerPort`): at every communication
point t_k it sends the measured signals in the step frames of its layout (`hil.protocol.StepLayout`:
classic CAN ``FLX_Angles`` + ``FLX_Torques`` for a 2-channel robot, ``FLX_Sensors1`` for a
1-channel one, or ``FLX_StepFD`` on CAN FD), the last of which is the step's SYNC, and waits for the
command echoing k (``FLX_Command`` / ``FLX_CommandFD``), which the master then holds over
[t_k, t_k + Ts) -- exactly what the real robot's firmware does, so the controller cannot tell the
rig from hardware. Classic layout: ``FLX_Sync`` (the timebase: full step, mode, period) goes before
step 0 and then every 100 ms after a step's command, with the heartbeat, off the command's path.
The step frames are re-encoded in place (`hil.protocol.TxFrame`): no cantools call per step.

* ``lockstep``: the rig waits for every command (up to the command timeout, default 2 s): results
  are deterministic and equal to the in-process run within the CAN scaling resolution.
* ``realtime``: step k starts at the wall-clock deadline ``t_start + k Ts`` (`DeadlineClock`: sleep,
  then spin the last 200 us); the command of step k must arrive before the next deadline less the
  time the FMU step needs (`STEP_MARGIN`), else the previous command is held and a deadline miss counted. A rig
  woken more than Ts/2 late (host stall) counts an overrun and lets its time slip by the lateness
  rather than rushing through the missed deadlines with no time left for the controller.

Safety: the command timeout (default 3 Ts) is counted in the rig's own periods: 3 consecutive SYNCs
without an answer in their window -> the rig applies 0 V from that step on (the held command was
applied for at most 2 periods), sends ``FLX_RigFault(COMMAND_TIMEOUT)`` and heartbeat
``SAFE_STOP``, and reports it. Counting periods rather than wall time keeps a host stall that
freezes both processes from tripping it, while a dead controller trips it after exactly 3 periods.
Before the very first command 0 V is applied anyway and the controller gets `FIRST_COMMAND_TIMEOUT`
to start. A controller fault frame or a ``SAFE_STOP``/``FAULT`` controller heartbeat, or a sensor
value outside its DBC range (the plant left the sensors' range) -> 0 V too. A controller of another
protocol version or layout (its heartbeat's ``Version`` / ``Layout``, or a command frame of the
other layout) -> ``FLX_RigFault(PROTOCOL_MISMATCH)``: refused before the run, 0 V during it.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from cosim.builtin import available_systems, builtin_system
from cosim.master import Master
from cosim.recording import RunResult
from cosim.system import System
from cosim.system_toml import load_system

from hil.bus import LinkBus
from hil.errors import FrameRejected, LinkTimeout, ProtocolError
from hil.link_report import LinkReport
from hil.pacing import DeadlineClock, gc_paused, latency_stats
from hil.protocol import (CTRL_FAULT, CTRL_HEARTBEAT, FAULT_CODES, FAULT_NAMES, HEARTBEAT_PERIOD, LAYOUT_NAMES,
                          LAYOUTS, MODES, PROTOCOL_VERSION, RIG_FAULT, RIG_HEARTBEAT, SENSOR_INDEX, SENSOR_SIGNALS,
                          STATE_NAMES, STATES, SYNC, FrameCodec, channels_of, command_index, measured_index,
                          step_layout)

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


def load_rig_system(name_or_file: str | Path) -> System:
    """A built-in system by name, or a system TOML file."""
    path = Path(name_or_file)
    if path.suffix == ".toml" or path.exists():
        return load_system(path, check=False)
    if str(name_or_file) not in available_systems():
        raise ProtocolError(f"--system {name_or_file!r}: neither a TOML file nor a built-in system "
                            f"({', '.join(available_systems())})")
    return builtin_system(str(name_or_file))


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
    command_timeout : float, optional
        Seconds without an accepted command before 0 V (default 3 Ts real time, 2 s lock-step).
    layout : str
        ``"classic"`` (default) or ``"fd"``: the per-step frames (`hil.protocol.StepLayout`; the
        classic one has one rig frame per step for a 1-channel system, two for a 2-channel one).
    """

    def __init__(self, bus: LinkBus, measured: tuple[str, ...], commands: tuple[str, ...], sample_time: float,
                 mode: str = "realtime", command_timeout: float | None = None, layout: str = "classic") -> None:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r}: choose lockstep or realtime")
        self.bus = bus
        self.mode = mode
        self.measured = tuple(measured)
        self.commands = tuple(commands)
        self.sample_time: float | None = float(sample_time)
        self.ts = float(sample_time)
        self.period_us = int(round(self.ts * 1e6))
        if not 1 <= self.period_us <= 65535:
            raise ProtocolError(f"Ts = {self.ts} s: the protocol carries periods of 1 us .. 65.535 ms")
        self.command_timeout = float(command_timeout if command_timeout is not None else
                                     3 * self.ts if mode == "realtime" else LOCKSTEP_COMMAND_TIMEOUT)
        self.command_periods = max(1, int(round(self.command_timeout / self.ts)))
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
        self._sync_tx = self.codec.tx(SYNC)
        self._hb_tx = self.codec.tx(RIG_HEARTBEAT)
        self.report = LinkReport("rig", counts=self.codec.counts)
        self.report.extra.update({"layout": self.layout.name, "frames_per_step": self.layout.frames_per_step,
                                  "protocol_version": PROTOCOL_VERSION, "bus": bus.description})
        self.clock = DeadlineClock(self.ts)
        self.reset()

    def reset(self) -> None:
        """Back to step 0 (a new run)."""
        self.k = 0
        self.held = np.zeros(len(self.commands))
        self.safe_stopped_at: int | None = None
        self.peer_state = "UNKNOWN"
        self.peer_version: int | None = None
        self.peer_layout: int | None = None
        self.peer_fault: str | None = None
        self.latency: list[float] = []
        self.misses = 0
        self.missed_steps: list[int] = []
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
        self.codec.monitor.reset()

    # -- frames ---------------------------------------------------------------------------------
    def heartbeat(self, state: str | None = None, force: bool = False) -> None:
        """Send the rig heartbeat when due (or now with ``force``)."""
        now = time.monotonic()
        if force or now - self._last_heartbeat >= HEARTBEAT_PERIOD:
            self._last_heartbeat = now
            if state is None:
                state = "SAFE_STOP" if self.safe_stopped_at is not None else "RUNNING"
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
        """Process one received frame; returns the command values when it is the command of step k."""
        try:
            frame = self.codec.decode_fast(msg, time.monotonic())
        except FrameRejected as exc:
            logger.warning("rejected: %s", exc)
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
            if v[self._cmd_echo] != k % self.layout.step_modulo:
                self.late_commands += 1
                return None
            return [v[p] for p in self._cmd_pos]
        if frame.name == CTRL_HEARTBEAT:
            self.peer_state = STATE_NAMES.get(int(frame.get("State")), "?")
            self.peer_version, self.peer_layout = int(frame.get("Version")), int(frame.get("Layout"))
            why = self._mismatch()
            if why is not None and self.safe_stopped_at is None and k >= 0:
                self._safe_stop(k, "PROTOCOL_MISMATCH", why)
            elif self.peer_state in ("SAFE_STOP", "FAULT") and self.safe_stopped_at is None and k > 0:
                self._safe_stop(k, "PEER_FAULT", f"controller heartbeat reports {self.peer_state}")
        elif frame.name == CTRL_FAULT:
            code = FAULT_NAMES.get(int(frame.get("Code")), str(frame.get("Code")))
            if k < 0:  # before the start: wait_for_controller refuses to start
                self.peer_fault = code
            elif self.safe_stopped_at is None:
                self._safe_stop(k, "PEER_FAULT", f"the controller reported fault {code}")
        return None

    def _safe_stop(self, k: int, code: str, reason: str) -> None:
        self.safe_stopped_at = k
        self.held[:] = 0.0
        r = self.report
        r.ok, r.code, r.reason = False, code, f"{reason}: 0 V applied from step {k} (t = {k * self.ts:.6g} s)"
        logger.error("rig safe stop: %s", r.reason)
        self.bus.send(self.codec.tx(RIG_FAULT).encode(FAULT_CODES[code], max(k, 0)))
        self.heartbeat("SAFE_STOP", force=True)

    def wait_for_controller(self, timeout: float) -> None:
        """Send READY heartbeats until the controller's heartbeat is seen.

        Raises
        ------
        LinkTimeout
            No controller heartbeat within ``timeout`` [s].
        ProtocolError
            The controller speaks another protocol version or layout (told with
            ``FLX_RigFault(PROTOCOL_MISMATCH)`` first), or it reported a fault before the start.
        """
        end = time.monotonic() + timeout
        while True:
            why = self._mismatch()
            if why is not None:
                self.bus.send(self.codec.tx(RIG_FAULT).encode(FAULT_CODES["PROTOCOL_MISMATCH"], 0))
                self.heartbeat("FAULT", force=True)
                raise ProtocolError(why)
            if self.peer_fault is not None:
                hint = (" (another protocol version or layout: --fd on both or on neither)"
                        if self.peer_fault == "PROTOCOL_MISMATCH" else "")
                raise ProtocolError(f"the controller reported fault {self.peer_fault} before the start{hint}")
            if self.peer_state in ("READY", "RUNNING"):
                return
            if self.peer_state in ("SAFE_STOP", "FAULT"):
                raise ProtocolError(f"the controller's heartbeat reports {self.peer_state} before the start")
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
        self.k = k + 1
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
        # at least MIN_WINDOW Ts after the SYNC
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
            self.misses += 1
            if len(self.missed_steps) < MISSED_STEPS_KEPT:
                self.missed_steps.append(k)
            self._missed_in_row += 1
            self.latency.append(float("nan"))
            if not realtime:
                self._safe_stop(k, "COMMAND_TIMEOUT", f"no command within {self.command_timeout} s at step {k}")
            elif self.last_command_step is None:
                # before the first command the rig holds 0 V anyway: allow for the controller's start-up
                if time.monotonic() - self._last_cmd_time > FIRST_COMMAND_TIMEOUT:
                    self._safe_stop(k, "COMMAND_TIMEOUT",
                                    f"no first command within {FIRST_COMMAND_TIMEOUT} s of the first SYNC")
            elif self._missed_in_row >= self.command_periods:
                self._safe_stop(k, "COMMAND_TIMEOUT",
                                f"no command for {self._missed_in_row} periods (timeout "
                                f"{self.command_periods} periods = {self.command_periods * self.ts:.6g} s) "
                                f"after step {self.last_command_step}")
        # between two steps, off the command's path: the heartbeat and the classic timebase when due
        if self.safe_stopped_at is None:
            if self.layout.timebase and time.monotonic() - self._last_timebase >= HEARTBEAT_PERIOD:
                self._timebase(k + 1)
            self.heartbeat()
        out[:] = self.held
        self._returned_at = time.perf_counter()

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
            "loop_overruns": self.overruns,
            "time_slip_s": self.slip,
            "late_commands": self.late_commands,
            "command_latency": latency_stats(self.latency),
            "command_timeout_s": self.command_timeout,
            "command_timeout_periods": self.command_periods if self.mode == "realtime" else None,
            "safe_stop_step": self.safe_stopped_at,
            "last_command_step": self.last_command_step,
        }


def run_rig(system: System, bus: LinkBus, mode: str = "realtime", duration: float | None = None,
            command_timeout: float | None = None, wait_controller: float = 30.0,
            out_dir: str | Path | None = None, layout: str = "classic") -> tuple[RunResult, LinkReport]:
    """Run ``system`` as a virtual rig on ``bus`` until ``duration`` (default: its stop time), with
    the per-step frames of ``layout`` (``"classic"`` or ``"fd"``).

    Returns
    -------
    (RunResult, LinkReport)
        The co-simulation record (``port.*`` columns: the voltages actually applied) and the link
        report (``ok`` False after a safety reaction, with the reason).
    """
    measured = tuple(system.measured)
    commands = tuple(system.commands)
    s = system.settings
    if duration is not None and duration > s.stop_time - s.start_time:
        system = system.copy()
        system.settings.stop_time = system.settings.start_time + float(duration)
    with Master(system) as master:
        port = CanRigPort(bus, measured, commands, master.settings.step_size, mode=mode,
                          command_timeout=command_timeout, layout=layout)
        port.wait_for_controller(wait_controller)
        with gc_paused(mode == "realtime"):
            result = master.run(port, duration=duration,
                                metadata={"hil": {"mode": mode, "bus": bus.description, "layout": layout}})
        report = port.report
        report.steps = port.k
        report.extra.update(port.timing())
        if report.ok:
            report.reason = f"finished {port.k} steps ({mode})"
        port.heartbeat("FINISHED" if report.ok else "SAFE_STOP", force=True)
        port.heartbeat("FINISHED" if report.ok else "SAFE_STOP", force=True)
    if out_dir is not None:
        out = Path(out_dir)
        result.save(out)
        (out / "link.json").write_text(json.dumps(report.as_dict(), indent=2))
    return result, report
