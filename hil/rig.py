"""The virtual rig: the FMU co-simulation of a robot behind the flexlink CAN protocol.

`CanRigPort` is the master's controller port (`cosim.port.ControllerPort`): at every communication
point t_k it sends the measured signals as ``FLX_Angles`` + ``FLX_Torques`` followed by
``FLX_Sync(Step = k)`` and waits for the ``FLX_Command`` echoing k, which the master then holds
over [t_k, t_k + Ts) -- exactly what the real robot's firmware does, so the controller cannot tell
the rig from hardware.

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
value outside its DBC range (the plant left the sensors' range) -> 0 V too.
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
from hil.protocol import (ANGLES, COMMAND, COMMAND_SIGNALS, CTRL_FAULT, CTRL_HEARTBEAT, FAULT_CODES,
                          FAULT_NAMES, HEARTBEAT_PERIOD, MODES, RIG_FAULT, RIG_HEARTBEAT, STATE_NAMES,
                          STATES, SYNC, TORQUES, FrameCodec, measured_slots)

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
    """

    def __init__(self, bus: LinkBus, measured: tuple[str, ...], commands: tuple[str, ...], sample_time: float,
                 mode: str = "realtime", command_timeout: float | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r}: choose lockstep or realtime")
        self.bus = bus
        self.mode = mode
        self.measured = tuple(measured)
        self.commands = tuple(commands)
        self.sample_time: float | None = float(sample_time)
        self.ts = float(sample_time)
        self.command_timeout = float(command_timeout if command_timeout is not None else
                                     3 * self.ts if mode == "realtime" else LOCKSTEP_COMMAND_TIMEOUT)
        self.command_periods = max(1, int(round(self.command_timeout / self.ts)))
        self._slots = measured_slots(self.measured)
        self._cmd_sigs = []
        for c in self.commands:
            if c not in COMMAND_SIGNALS:
                raise ProtocolError(f"command {c!r} has no CAN signal ({', '.join(COMMAND_SIGNALS)})")
            self._cmd_sigs.append(COMMAND_SIGNALS[c])
        self.codec = FrameCodec(node="Rig")
        self.report = LinkReport("rig", counts=self.codec.counts)
        self.clock = DeadlineClock(self.ts)
        self.reset()

    def reset(self) -> None:
        """Back to step 0 (a new run)."""
        self.k = 0
        self.held = np.zeros(len(self.commands))
        self.safe_stopped_at: int | None = None
        self.peer_state = "UNKNOWN"
        self.latency: list[float] = []
        self.misses = 0
        self.overruns = 0
        self.late_commands = 0
        self._last_cmd_time: float | None = None
        self.last_command_step: int | None = None
        self._missed_in_row = 0
        self._returned_at: float | None = None
        self._step_cost = 0.0
        self.slip = 0.0
        self._last_heartbeat = -1e9
        self.codec.monitor.reset()

    # -- frames ---------------------------------------------------------------------------------
    def _send(self, name: str, values: dict[str, float]) -> None:
        self.bus.send(self.codec.encode(name, values))

    def heartbeat(self, state: str | None = None, force: bool = False) -> None:
        """Send the rig heartbeat when due (or now with ``force``)."""
        now = time.monotonic()
        if force or now - self._last_heartbeat >= HEARTBEAT_PERIOD:
            self._last_heartbeat = now
            if state is None:
                state = "SAFE_STOP" if self.safe_stopped_at is not None else "RUNNING"
            self._send(RIG_HEARTBEAT, {"State": STATES[state], "Rejected": min(self.codec.counts.total, 65535)})

    def _handle(self, msg: Any, k: int) -> np.ndarray | None:
        """Process one received frame; returns the command values when it is the command of step k."""
        try:
            frame = self.codec.decode(msg, now=time.monotonic())
        except FrameRejected as exc:
            logger.warning("rejected: %s", exc)
            return None
        if frame is None:
            return None
        if frame.name == COMMAND:
            if int(frame.values["StepEcho"]) != (k & 0xFF):
                self.late_commands += 1
                return None
            return np.array([frame.values[s] for s in self._cmd_sigs])
        if frame.name == CTRL_HEARTBEAT:
            self.peer_state = STATE_NAMES.get(int(frame.values["State"]), "?")
            if self.peer_state in ("SAFE_STOP", "FAULT") and self.safe_stopped_at is None and k > 0:
                self._safe_stop(k, "PEER_FAULT", f"controller heartbeat reports {self.peer_state}")
        elif frame.name == CTRL_FAULT:
            code = FAULT_NAMES.get(int(frame.values["Code"]), str(frame.values["Code"]))
            if self.safe_stopped_at is None:
                self._safe_stop(k, "PEER_FAULT", f"the controller reported fault {code}")
        return None

    def _safe_stop(self, k: int, code: str, reason: str) -> None:
        self.safe_stopped_at = k
        self.held[:] = 0.0
        r = self.report
        r.ok, r.code, r.reason = False, code, f"{reason}: 0 V applied from step {k} (t = {k * self.ts:.6g} s)"
        logger.error("rig safe stop: %s", r.reason)
        self._send(RIG_FAULT, {"Code": FAULT_CODES[code], "Step": k})
        self.heartbeat("SAFE_STOP", force=True)

    def wait_for_controller(self, timeout: float) -> None:
        """Send READY heartbeats until the controller's heartbeat is seen.

        Raises
        ------
        LinkTimeout
            No controller heartbeat within ``timeout`` [s].
        """
        end = time.monotonic() + timeout
        while self.peer_state not in ("READY", "RUNNING"):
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
        self.heartbeat()
        if self.safe_stopped_at is not None:
            out[:] = 0.0
            return
        ang = {"Theta1": 0.0, "Theta2": 0.0}
        tor = {"Gamma1": 0.0, "Gamma2": 0.0}
        for (frame, sig), v in zip(self._slots, measured):
            (ang if frame == ANGLES else tor)[sig] = float(v)
        try:
            angles = self.codec.encode(ANGLES, ang)
            torques = self.codec.encode(TORQUES, tor)
        except ProtocolError as exc:  # the plant left the sensors' range: what firmware must do too
            self._safe_stop(k, "OUT_OF_RANGE", f"sensor value out of its DBC range at step {k} ({exc})")
            out[:] = 0.0
            return
        self.bus.send(angles)
        self.bus.send(torques)
        self._send(SYNC, {"Mode": MODES[self.mode], "Step": k, "Period": int(round(self.ts * 1e6))})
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
        while got is None and self.safe_stopped_at is None:
            remaining = limit - time.perf_counter()
            if remaining <= 0:
                break
            msg = self.bus.recv(remaining)
            if msg is not None:
                got = self._handle(msg, k)
        if got is not None:
            self.latency.append(time.perf_counter() - sent)
            self._last_cmd_time = time.monotonic()
            self.last_command_step = k
            self._missed_in_row = 0
            self.held[:] = got
        elif self.safe_stopped_at is None:
            self.misses += 1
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
            out_dir: str | Path | None = None) -> tuple[RunResult, LinkReport]:
    """Run ``system`` as a virtual rig on ``bus`` until ``duration`` (default: its stop time).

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
                          command_timeout=command_timeout)
        port.wait_for_controller(wait_controller)
        with gc_paused(mode == "realtime"):
            result = master.run(port, duration=duration,
                                metadata={"hil": {"mode": mode, "bus": bus.description}})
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
