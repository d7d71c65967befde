"""Processes of a HIL test session: the flexlink CLI started as real processes on one bus.

Shared by the hil tests (imported by name, not through ``conftest``, so that no other test
folder's conftest can shadow it); ``conftest.py`` turns `Session` into fixtures.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from hil.bus import RemoteBusServer
from hil.lockstep import child_env

FLEXLINK = [sys.executable, "-m", "flexlink.cli"]


def _rt_priority() -> int:
    """5 when this host lets us use SCHED_RR (real-time sessions then survive host load far better:
    see docs/can_protocol.md), else 0."""
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(5))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (PermissionError, OSError, AttributeError):
        return 0
    return 5


RT_PRIORITY = _rt_priority()


def wait_for_rig_server(rig: subprocess.Popen, port: int, timeout: float = 30.0) -> None:
    """Wait until the bus server that ``rig`` (``--start-remote-server PORT``) started accepts on ``port``."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            assert time.monotonic() < deadline and rig.poll() is None, "the rig did not start its server"
            time.sleep(0.1)


class Session:
    """Processes started by one test, all killed at teardown."""

    def __init__(self, server: RemoteBusServer, tmp: Path) -> None:
        self.server = server
        self.tmp = tmp
        self.procs: list[subprocess.Popen] = []

    def start(self, *args: str, bus: bool = True) -> subprocess.Popen:
        cmd = [*FLEXLINK, *args, *(self.server.cli_args() if bus else [])]
        p = subprocess.Popen(cmd, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.procs.append(p)
        return p

    def controller(self, law: str = "foc", *extra: str) -> subprocess.Popen:
        return self.start("controller", "--link", "can", "--controller", law,
                          "--rt-priority", str(RT_PRIORITY), *extra)

    def rig(self, mode: str, duration: float, out: str = "rig", system: str = "flexlink2dof",
            *extra: str) -> subprocess.Popen:
        return self.start("rig", "--system", system, "--mode", mode, "--duration", str(duration),
                          "--out", str(self.tmp / out), "--rt-priority", str(RT_PRIORITY), *extra)

    def wait_for_step(self, step: int, timeout: float = 60.0) -> None:
        """Block until the rig reaches step ``step`` (a third client listens; any layout)."""
        from hil.protocol import FrameCodec, StepAssembler

        codec = FrameCodec(node="Controller")  # the rig's frames
        steps = StepAssembler()
        deadline = time.monotonic() + timeout
        with self.server.open() as bus:
            while time.monotonic() < deadline:
                for p in self.procs:
                    if p.poll() is not None:
                        raise AssertionError(f"{p.args} exited early: {p.communicate()}")
                msg = bus.recv(0.2)
                if msg is None:
                    continue
                try:
                    frame = codec.decode_fast(msg, 0.0)
                except Exception:  # noqa: BLE001 - only the steps matter here
                    continue
                if frame is None:
                    continue
                if frame.role == "timebase" and frame.get("Step") >= step:
                    return
                k = steps.feed(frame)
                if k is not None and k >= step:
                    return
        raise AssertionError(f"no SYNC step {step} within {timeout} s")

    def close(self) -> None:
        """Kill and reap every process started so far."""
        for p in self.procs:
            if p.poll() is None:
                p.kill()
            p.communicate()
        self.procs = []


def finish(p: subprocess.Popen, timeout: float = 60.0) -> tuple[int, dict | None, str]:
    """Wait for ``p``; returns (status, the JSON report on stdout or None, stderr)."""
    out, err = p.communicate(timeout=timeout)
    try:
        report = json.loads(out) if out.strip() else None
    except json.JSONDecodeError:
        report = None
    return p.returncode, report, err


def kill(p: subprocess.Popen) -> float:
    """SIGKILL ``p``; returns the time of the kill (monotonic)."""
    os.kill(p.pid, signal.SIGKILL)
    return time.monotonic()
