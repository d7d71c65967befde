"""Running the kit: one bus and (optionally) one DUT process per scenario, the verdicts, the report.

The device under test (DUT) is either managed by the user (a rig on the bench, a firmware on a
development board: the kit asks for a fresh session before each scenario and waits for its first
heartbeat) or started by the kit for each scenario from ``dut_command`` (an argument list or a
string with ``{bus}`` -- replaced by ``--interface I --channel C ...`` -- or ``{interface}`` /
``{channel}``), and stopped (SIGTERM, then SIGKILL) once the scenario's observation is over. With
``virtual=True`` the kit starts a python-can-remote server on 127.0.0.1 per scenario, so scenarios
can run side by side (``jobs``); the default DUT is then our own rig or controller.
"""

from __future__ import annotations

import logging
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.bus import LinkBus, RemoteBusServer, open_bus
from hil.conformance import play_controller, play_rig
from hil.conformance.judge import judge_controller, judge_rig
from hil.conformance.player import KitOptions
from hil.conformance.rules import Verdict
from hil.conformance.trace import Trace
from hil.errors import LinkError, ProtocolError
from hil.node import write_text_atomic

logger = logging.getLogger(__name__)

ROLES = ("rig", "controller")
DUT_STOP_WAIT = 5.0


def scenarios_of(role: str) -> tuple[str, ...]:
    """The scenarios the kit plays against a DUT of ``role``."""
    if role == "rig":
        return play_controller.SCENARIOS
    if role == "controller":
        return play_rig.SCENARIOS
    raise ProtocolError(f"--role {role!r}: choose rig (the DUT is a rig) or controller (the DUT is a controller)")


def default_dut_command(role: str, options: KitOptions) -> list[str]:
    """Our own rig or controller as the DUT (``--virtual`` without ``--dut-command``)."""
    flexlink = [sys.executable, "-m", "flexlink.cli"]
    if role == "rig":
        cmd = [*flexlink, "rig", "--system", "flexlink2dof", "--mode", "realtime", "--duration", "1.5", "{bus}"]
        return cmd + (["--fd"] if options.layout == "fd" else [])
    law = "foc" if options.channels == 2 else "dalpha"
    cmd = [*flexlink, "controller", "--link", "can", "--controller", law, "--sample-time", repr(options.sample_time),
           "{bus}"]
    return cmd + (["--fd"] if options.layout == "fd" else [])


@dataclass
class BusSpec:
    """How the kit and the DUT reach one scenario's bus."""

    interface: str | None = None
    channel: str | None = None
    bitrate: int | None = None
    options: dict[str, Any] = field(default_factory=dict)

    def args(self) -> list[str]:
        """Command-line form for ``flexlink rig/controller``."""
        out = []
        if self.interface:
            out += ["--interface", self.interface]
        if self.channel:
            out += ["--channel", self.channel]
        if self.bitrate:
            out += ["--bitrate", str(self.bitrate)]
        for k, v in self.options.items():
            if k != "fd":
                out += ["--bus-option", f"{k}={v}"]
        return out

    def open(self) -> LinkBus:
        return open_bus(self.interface, self.channel, self.bitrate, **self.options)


@dataclass
class Report:
    """The outcome of one kit run."""

    role: str
    verdicts: list[Verdict]
    scenarios: list[str]
    traces: dict[str, Trace]
    dut_output: dict[str, str] = field(default_factory=dict)
    duration: float = 0.0
    dut: str = ""

    @property
    def failed(self) -> list[Verdict]:
        return [v for v in self.verdicts if v.status == "FAIL"]

    @property
    def ok(self) -> bool:
        """True when no rule failed."""
        return not self.failed

    def text(self) -> str:
        """The printed report: one line per rule, the frames of each failure below it."""
        lines = [f"flexlink conformance, role {self.role}: {len(self.scenarios)} scenarios "
                 f"({', '.join(self.scenarios)}) against {self.dut or 'the DUT'} in {self.duration:.1f} s"]
        for v in self.verdicts:
            lines.append(f"{v.status:<4}  {v.rule.id:<9} {v.rule.title}")
            if v.reason:
                lines.append(f"      {'-> ' if v.status == 'FAIL' else ''}{v.reason}")
            for f in v.frames[:16]:
                lines.append(f"        {f}")
        n = {s: sum(v.status == s for v in self.verdicts) for s in ("PASS", "FAIL", "SKIP")}
        lines.append(f"{len(self.verdicts)} rules: {n['PASS']} PASS, {n['FAIL']} FAIL, {n['SKIP']} SKIP")
        for name, trace in self.traces.items():
            for note in trace.notes:
                lines.append(f"note ({name}): {note}")
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly form."""
        return {"role": self.role, "ok": self.ok, "scenarios": self.scenarios, "duration_s": self.duration,
                "rules": [{"id": v.rule.id, "title": v.rule.title, "status": v.status, "reason": v.reason,
                           "scenario": v.scenario, "frames": v.frames} for v in self.verdicts],
                "notes": {k: t.notes for k, t in self.traces.items() if t.notes}}


def _dut_argv(command: Sequence[str] | str, bus: BusSpec) -> list[str]:
    parts = shlex.split(command) if isinstance(command, str) else list(command)
    out: list[str] = []
    for p in parts:
        if p == "{bus}":
            out += bus.args()
        else:
            out.append(p.replace("{interface}", bus.interface or "").replace("{channel}", bus.channel or ""))
    return out


def _stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(DUT_STOP_WAIT)
        except subprocess.TimeoutExpired:
            proc.kill()
    try:
        _, err = proc.communicate(timeout=DUT_STOP_WAIT)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return (err or "")[-4000:]


def _scenario(role: str, name: str, bus: BusSpec, dut_command: Sequence[str] | str | None,
              options: KitOptions, announce: Callable[[str], None] | None) -> tuple[Trace, Any, str]:
    trace = Trace(name)
    proc = None
    output = ""
    with bus.open() as kit_bus:
        if dut_command is not None:
            from hil.lockstep import child_env

            argv = _dut_argv(dut_command, bus)
            proc = subprocess.Popen(argv, env=child_env(), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.PIPE, text=True)
            trace.dut_started_by_kit = True
        elif announce is not None:
            announce(f"scenario {name}: start a fresh session of the {role} under test now")
        try:
            module = play_controller if role == "rig" else play_rig
            player = module.play(kit_bus, trace, name, options)
        finally:
            if proc is not None:
                output = _stop(proc)
    return trace, player, output


def run_conformance(role: str, bus: BusSpec | None = None, dut_command: Sequence[str] | str | None = None,
                    scenarios: Sequence[str] | None = None, options: KitOptions | None = None,
                    virtual: bool = False, jobs: int = 1, trace_dir: str | Path | None = None,
                    announce: Callable[[str], None] | None = None) -> Report:
    """Run the kit's scenarios against a DUT of ``role`` and judge every rule.

    Parameters
    ----------
    role : str
        ``"rig"`` (the DUT is a rig: the kit plays the controller) or ``"controller"``.
    bus : BusSpec, optional
        The bus (required unless ``virtual``).
    dut_command : sequence of str or str, optional
        Start the DUT per scenario (see the module docstring); None: the user starts it.
    scenarios : sequence of str, optional
        A subset of `scenarios_of` (default: all).
    options : KitOptions, optional
    virtual : bool
        One python-can-remote server on 127.0.0.1 per scenario; default DUT `default_dut_command`.
    jobs : int
        Scenarios run side by side (only with ``virtual``: each has its own bus).
    trace_dir : path, optional
        Write every scenario's frames there (``<scenario>.txt``).
    announce : callable, optional
        Called with a line to print before a scenario that needs the user to (re)start the DUT.

    Returns
    -------
    Report
    """
    options = options or KitOptions()
    names = list(scenarios or scenarios_of(role))
    unknown = sorted(set(names) - set(scenarios_of(role)))
    if unknown:
        raise ProtocolError(f"--scenario {', '.join(unknown)}: the {role} scenarios are "
                            f"{', '.join(scenarios_of(role))}")
    if not virtual and bus is None:
        raise ProtocolError("conformance: give the bus (--interface/--channel) or --virtual")
    if jobs > 1 and not virtual:
        raise ProtocolError(f"--jobs {jobs}: scenarios run side by side only with --virtual (one bus each); "
                            "on a shared bus use --jobs 1")
    if virtual and dut_command is None:
        dut_command = default_dut_command(role, options)
    started = time.monotonic()
    servers: list[RemoteBusServer] = []
    results: dict[str, tuple[Trace, Any, str]] = {}
    try:
        specs = {}
        for name in names:
            if virtual:
                srv = RemoteBusServer()
                servers.append(srv)
                specs[name] = BusSpec("remote", srv.url)
            else:
                specs[name] = bus
        with ThreadPoolExecutor(max_workers=max(1, int(jobs))) as pool:
            futures = {name: pool.submit(_scenario, role, name, specs[name], dut_command, options, announce)
                       for name in names}
            for name in names:
                results[name] = futures[name].result()
    finally:
        for srv in servers:
            srv.stop()
    traces = {n: r[0] for n, r in results.items()}
    players = {n: r[1] for n, r in results.items()}
    judge = judge_rig if role == "rig" else judge_controller
    verdicts = judge(traces, players, options)
    report = Report(role, verdicts, names, traces, {n: r[2] for n, r in results.items()},
                    time.monotonic() - started,
                    dut=" ".join(dut_command) if isinstance(dut_command, (list, tuple)) else (dut_command or ""))
    if trace_dir is not None:
        out = Path(trace_dir)
        for n, t in traces.items():
            write_text_atomic(out / f"{n}.txt", "\n".join([f.line(t.t0) for f in t.frames] +
                                                       [f"mark {k} +{v - t.t0:.4f} s" for k, v in t.marks.items()] +
                                                       [f"note {x}" for x in t.notes]) + "\n")
            if report.dut_output.get(n):
                write_text_atomic(out / f"{n}.dut-stderr.txt", report.dut_output[n])
    return report


__all__ = ["ROLES", "BusSpec", "Report", "run_conformance", "scenarios_of", "default_dut_command", "LinkError"]
