"""Every stop says so on the bus (issue 16, rule SAFE-3 of docs/can_protocol.md): a control law that
fails ("target not reachable"), SIGTERM / SIGINT of the controller or of the rig -> the 0 V reaction,
the fault frame with its code and the SAFE_STOP heartbeat, before the process exits; the error
message names the law. Plus the rig's own bus server dying with a SIGKILLed rig (issue 14).

The controller runs as a real ``flexlink controller`` process on a python-can-remote bus; the test
plays the rig frame by frame (`ScriptedRig`), so the exact frames the controller sends are checked.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

from hil.bus import LinkBus, free_port
from hil.lockstep import child_env
from hil.protocol import (ANGLES, COMMAND, CTRL_FAULT, CTRL_HEARTBEAT, FAULT_NAMES, RIG_HEARTBEAT,
                          STATE_NAMES, STATES, SYNC, TORQUES, FrameCodec)
from hil_session import FLEXLINK, finish, wait_for_rig_server

TS_US = 2000


class ScriptedRig:
    """The test as the rig: lock-step steps of chosen sensor values; records the controller's frames."""

    def __init__(self, bus: LinkBus) -> None:
        self.bus = bus
        self.tx = FrameCodec()
        self.rx = FrameCodec(node="Rig")
        self.seen: list = []  # (name, values) of every controller frame, in order

    def _recv(self, timeout: float):
        msg = self.bus.recv(timeout)
        if msg is None:
            return None
        frame = self.rx.decode(msg, time.monotonic())
        if frame is not None:
            self.seen.append((frame.name, dict(frame.values)))
        return frame

    def heartbeat(self, state: str = "READY") -> None:
        self.bus.send(self.tx.encode(RIG_HEARTBEAT, {"State": STATES[state], "Rejected": 0, "Version": 2,
                                                     "Layout": 0}))

    def start(self, timeout: float = 60.0) -> None:
        """READY heartbeats until the controller's READY heartbeat, then FLX_Sync(Step 0)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.heartbeat()
            frame = self._recv(0.1)
            if frame is not None and frame.name == CTRL_HEARTBEAT and STATE_NAMES[int(frame.values["State"])] == "READY":
                self.heartbeat()
                self.bus.send(self.tx.encode(SYNC, {"Mode": 0, "Step": 0, "Period": TS_US}))
                return
        raise AssertionError("no READY heartbeat of the controller")

    def step(self, k: int, gamma: float = 0.0, timeout: float = 5.0) -> dict | None:
        """Send step k; return the values of its command (None: none within ``timeout``)."""
        self.bus.send(self.tx.encode(ANGLES, {"Step": k % 4096, "Theta1": 0.0, "Theta2": 0.0}))
        self.bus.send(self.tx.encode(TORQUES, {"Step": k % 4096, "Gamma1": gamma, "Gamma2": gamma}))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            frame = self._recv(end - time.monotonic())
            if frame is not None and frame.name == COMMAND and int(frame.values["StepEcho"]) == k % 4096:
                return dict(frame.values)
            if frame is not None and frame.name == CTRL_FAULT:
                return None
        return None

    def listen(self, duration: float) -> None:
        end = time.monotonic() + duration
        while time.monotonic() < end:
            self._recv(end - time.monotonic())

    def fault_frames(self) -> list[tuple[str, int]]:
        return [(FAULT_NAMES[int(v["Code"])], int(v["Step"])) for n, v in self.seen if n == CTRL_FAULT]

    def assert_safe_stop(self, code: str, step: int) -> None:
        """The controller's last frames: 0 V command, FLX_CtrlFault(code, step), heartbeat SAFE_STOP."""
        assert self.fault_frames() == [(code, step)], self.seen[-6:]
        i = next(i for i, (n, _) in enumerate(self.seen) if n == CTRL_FAULT)
        before = [v for n, v in self.seen[:i] if n == COMMAND]
        assert before and before[-1]["Q1"] == 0.0 and before[-1]["Q2"] == 0.0, self.seen[i - 3:i + 1]
        assert int(before[-1]["StepEcho"]) == step % 4096
        after = self.seen[i + 1:]
        assert after and after[0][0] == CTRL_HEARTBEAT and STATE_NAMES[int(after[0][1]["State"])] == "SAFE_STOP", after
        assert not [n for n, _ in after if n == COMMAND], "a command after the fault frame"


def _steps(rig: ScriptedRig, ctrl: subprocess.Popen, n: int) -> None:
    """Steps 0 .. n-1, each answered (else: the controller's own account of why not)."""
    for k in range(n):
        if rig.step(k) is None:
            rig.listen(0.3)
            ctrl.terminate()
            status, report, err = finish(ctrl, timeout=30)
            raise AssertionError(f"step {k} not answered: {rig.seen[-4:]}; controller exit {status}, "
                                 f"{(report or {}).get('reason')}; {err[-2000:]}")


def _controller(server, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([*FLEXLINK, "controller", "--link", "can", "--controller", "foc", *extra,
                             *server.cli_args()], env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def test_unreachable_target_fault_frame_names_the_law(server) -> None:
    """The FOC's "commanded link deflection is not reachable" (a plant outside the law's assumptions:
    0.2 N m on both gauges from step 5): 0 V, FLX_CtrlFault(INTERNAL), SAFE_STOP, exit 1, and the
    reason names the law, the step and the law's own message."""
    ctrl = _controller(server)
    try:
        with server.open() as bus:
            rig = ScriptedRig(bus)
            rig.start()
            _steps(rig, ctrl, 5)
            assert rig.step(5, gamma=0.2) is None or rig.step(6, gamma=0.2) is None
            rig.listen(0.3)
            status, report, err = finish(ctrl, timeout=30)
    finally:
        if ctrl.poll() is None:
            ctrl.kill()
            ctrl.communicate()
    assert status == 1, err
    assert report["code"] == "INTERNAL" and report["state"] == "SAFE_STOP", report
    step = report["steps"]
    assert report["reason"].startswith(f"control law foc failed at step {step}"), report["reason"]
    assert "not reachable" in report["reason"] and "KinematicsError" in report["reason"]
    rig.assert_safe_stop("INTERNAL", step)


def test_sigterm_to_controller_sends_shutdown(server) -> None:
    sig = signal.SIGTERM
    ctrl = _controller(server)
    try:
        with server.open() as bus:
            rig = ScriptedRig(bus)
            rig.start()
            _steps(rig, ctrl, 20)
            ctrl.send_signal(sig)
            rig.listen(1.0)
            status, report, err = finish(ctrl, timeout=30)
    finally:
        if ctrl.poll() is None:
            ctrl.kill()
            ctrl.communicate()
    assert status == 1, err
    assert report["code"] == "SHUTDOWN" and f"{sig.name} received" in report["reason"], report
    rig.assert_safe_stop("SHUTDOWN", 20)


def test_sigint_to_rig_sends_shutdown_and_writes_its_report(server, tmp_path: Path) -> None:
    """SIGINT (Ctrl-C) to a running ``flexlink rig``: FLX_RigFault(SHUTDOWN) and SAFE_STOP heartbeat (the
    controller, a real process, stops with PEER_FAULT), the results so far and link.json saved."""
    from hil_session import Session

    session = Session(server, tmp_path)
    try:
        ctrl = session.start("controller", "--link", "can", "--controller", "foc")
        rig = session.start("rig", "--system", "flexlink2dof", "--mode", "lockstep", "--duration", "30",
                            "--out", str(tmp_path / "rig"))
        session.wait_for_step(300)
        rig.send_signal(signal.SIGINT)
        rig_status, rig_report, rig_err = finish(rig, timeout=30)
        ctrl_status, ctrl_report, _ = finish(ctrl, timeout=30)
    finally:
        session.close()
    assert rig_status == 1, rig_err
    assert rig_report["code"] == "SHUTDOWN" and "SIGINT received" in rig_report["reason"], rig_report
    assert ctrl_status == 1 and ctrl_report["code"] == "PEER_FAULT", ctrl_report
    assert "SHUTDOWN" in ctrl_report["reason"] or "SAFE_STOP" in ctrl_report["reason"], ctrl_report
    saved = json.loads((tmp_path / "rig" / "link.json").read_text())
    assert saved["code"] == "SHUTDOWN" and saved["steps"] == rig_report["steps"] >= 300
    assert not list((tmp_path / "rig").glob(".link.json.tmp-*"))


def _server_child(pid: int) -> int:
    """The python-can-remote server among the children of process ``pid``."""
    for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split():
        try:
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"can_remote" in cmdline:
            return int(child)
    raise AssertionError(f"no python-can-remote server among the children of the rig (pid {pid})")


def _alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie has exited)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def _listening(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
    except OSError:
        return False
    return True


def test_sigkilled_rig_takes_its_bus_server_with_it() -> None:
    """``flexlink rig --start-remote-server``: SIGKILL the rig, its python-can-remote server exits
    too (PR_SET_PDEATHSIG) and the port stops listening (issue 14: it stayed orphaned)."""
    port = free_port()
    rig = subprocess.Popen([*FLEXLINK, "rig", "--system", "flexlink1dof", "--mode", "lockstep",
                            "--start-remote-server", str(port), "--wait-controller", "60"],
                           env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    server_pid: int | None = None
    try:
        wait_for_rig_server(rig, port)
        server_pid = _server_child(rig.pid)
        os.kill(rig.pid, signal.SIGKILL)
        rig.communicate(timeout=10)
        deadline = time.monotonic() + 5.0
        while _alive(server_pid) or _listening(port):
            assert time.monotonic() < deadline, f"the rig's bus server (pid {server_pid}) outlived the rig by 5 s"
            time.sleep(0.05)
    finally:
        if rig.poll() is None:
            rig.kill()
            rig.communicate()
        if server_pid is not None and _alive(server_pid):  # only when the test failed: no orphan left
            os.kill(server_pid, signal.SIGKILL)


def test_second_controller_on_the_bus_stops_the_session(session) -> None:
    """Two controllers on one bus (issue 16: the rig logged 1,626 sequence rejections and carried
    on): a second ``flexlink controller`` joining a running lock-step session stops it -- the rig
    safe-stops (its READY heartbeat looks like a restarted controller: PEER_FAULT; interleaved
    frames: E2E_ERROR), the first controller follows (PEER_FAULT), the newcomer refuses the
    RUNNING rig (PROTOCOL_MISMATCH)."""
    first = session.start("controller", "--link", "can", "--controller", "foc")
    rig = session.start("rig", "--system", "flexlink2dof", "--mode", "lockstep", "--duration", "30")
    session.wait_for_step(200)
    second = session.start("controller", "--link", "can", "--controller", "foc")
    rig_status, rig_report, rig_err = finish(rig, timeout=60)
    first_status, first_report, _ = finish(first, timeout=30)
    second_status, second_report, _ = finish(second, timeout=30)
    assert rig_status == 1 and rig_report["code"] in ("PEER_FAULT", "E2E_ERROR"), (rig_report, rig_err[-2000:])
    assert rig_report["safe_stop_step"] is not None and rig_report["safe_stop_step"] < 15000
    assert first_status == 1 and first_report["code"] == "PEER_FAULT", first_report
    assert second_status == 1 and second_report["code"] in ("PROTOCOL_MISMATCH", "PEER_FAULT"), second_report
    assert second_report["steps"] == 0
