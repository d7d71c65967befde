"""Controller and virtual rig as real processes on a python-can-remote bus (127.0.0.1).

Run these alone with ``pytest tests/hil/test_can_link.py``; each test starts its own bus server.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from hil_session import finish, kill, wait_for_rig_server
from quantizing_port import ANGLE_LSB, QuantizingLawPort
from cosim.builtin import builtin_system
from cosim.master import Master
from cosim.port import LawPort
from cosim.recording import load_run
from controller.registry import make_law


def test_rig_over_can_lockstep_matches_in_process(session) -> None:
    ctrl = session.controller("foc")
    rig = session.rig("lockstep", 1.0)
    rig_status, rig_report, rig_err = finish(rig)
    ctrl_status, ctrl_report, ctrl_err = finish(ctrl)
    assert rig_status == 0, rig_err
    assert ctrl_status == 0, ctrl_err
    assert rig_report["ok"] and ctrl_report["ok"] and ctrl_report["steps"] == 501
    assert rig_report["rejected_total"] == 0 and ctrl_report["rejected_total"] == 0
    over_can = load_run(session.tmp / "rig")
    with Master(builtin_system("flexlink2dof")) as m:
        plain = m.run(LawPort(make_law("foc")), duration=1.0)
        quantized = m.run(QuantizingLawPort(make_law("foc")), duration=1.0)
    # exactly the in-process run with the CAN scaling applied to sensors and commands ...
    assert over_can.columns == quantized.columns
    assert np.array_equal(over_can.data, quantized.data)
    # ... which stays within a few encoder counts of the unquantised run
    for c in ("plant.theta1", "plant.theta2", "plant.phi1", "plant.phi2"):
        assert np.max(np.abs(over_can[c] - plain[c])) < 10 * ANGLE_LSB, c
    assert np.max(np.abs(plain["port.q2"])) > 0.1  # the run moved the robot


# On this shared 2-core host, stalls of the bus server or of a process longer than 3 periods happen
# every few seconds of a 500 Hz session (fewer under SCHED_RR, which the fixtures use when allowed);
# the safety reactions under test must then trip too. The fault-injection tests therefore give the
# side not under test a wide timeout, inject their fault early (step 100) and, when the session
# tripped on its own before the fault was injected -- a distinct outcome, the peer still alive --
# start a fresh session (at most 3 attempts). What is asserted after the fault is never relaxed.
ATTEMPTS = 3
# ... and they run the robot at Ts = 10 ms (the 2-DOF system and the law retuned for it): the
# "within 3 periods" under test is then 30 ms, beyond most host stalls, and the assertions keep
# their strictness in periods.
FAULT_TS = 0.01


@pytest.fixture
def slow_system(tmp_path) -> str:
    """The built-in 2-DOF system file with Ts = FAULT_TS (everything else unchanged)."""
    from cosim.builtin import system_path

    text = system_path("flexlink2dof").read_text()
    assert "step_size = 0.002" in text
    path = tmp_path / "flexlink2dof_10ms.toml"
    path.write_text(text.replace("step_size = 0.002", f"step_size = {FAULT_TS}"))
    return str(path)


def test_killed_controller_rig_applies_zero_volts_within_3_periods(session, slow_system) -> None:
    for _ in range(ATTEMPTS):
        # only the rig's timeout is under test
        ctrl = session.controller("foc", "--sensor-timeout", "1", "--sample-time", str(FAULT_TS))
        rig = session.rig("realtime", 3.0, "rig", slow_system, "--command-timeout", "3p")
        try:
            session.wait_for_step(100)
        except AssertionError:
            session.close()
            continue
        if ctrl.poll() is not None:  # tripped before the kill
            session.close()
            continue
        kill(ctrl)
        status, report, err = finish(rig)
        if report is not None and report["last_command_step"] is not None and report["last_command_step"] < 100:
            session.close()
            continue
        break
    else:
        pytest.fail(f"{ATTEMPTS} sessions tripped before the fault was injected (host too loaded)")
    assert status == 1, err
    assert report["code"] == "COMMAND_TIMEOUT" and "0 V applied" in report["reason"]
    assert report["command_timeout_periods"] == 3
    stop, last = report["safe_stop_step"], report["last_command_step"]
    assert 1 <= stop - last <= 3
    run = load_run(session.tmp / "rig")
    k = np.rint(run.time / FAULT_TS).astype(int)
    assert np.all(run["port.q1"][k >= stop] == 0.0) and np.all(run["port.q2"][k >= stop] == 0.0)
    assert np.any(run["port.q2"][k <= last] != 0.0)


def test_killed_rig_controller_stops_with_clear_message(session, slow_system) -> None:
    for _ in range(ATTEMPTS):
        ctrl = session.controller("foc", "--sample-time", str(FAULT_TS), "--sensor-timeout", "30ms")
        rig = session.rig("realtime", 6.0, "rig", slow_system, "--command-timeout", "1")
        try:
            session.wait_for_step(100)
        except AssertionError:
            session.close()
            continue
        if ctrl.poll() is not None or rig.poll() is not None:
            session.close()
            continue
        t_kill = kill(rig)
        status, report, err = finish(ctrl, timeout=10)
        if report is not None and report["code"] == "PEER_FAULT":  # the rig tripped before dying
            session.close()
            continue
        break
    else:
        pytest.fail(f"{ATTEMPTS} sessions tripped before the fault was injected (host too loaded)")
    assert time.monotonic() - t_kill < 5.0
    assert status == 1
    assert report["code"] == "SENSOR_TIMEOUT", report
    assert report["sensor_timeout_s"] == pytest.approx(3 * FAULT_TS)
    assert "no SYNC from the rig" in report["reason"] and "rig stopped or died" in report["reason"]
    assert "safe stop" in err


def test_stopped_bus_server_reported_by_both_sides(session, server) -> None:
    ctrl = session.controller("foc", "--sensor-timeout", "5")
    rig = session.rig("realtime", 8.0, "rig", "flexlink2dof", "--command-timeout", "5")
    session.wait_for_step(200)
    server.stop()
    t_stop = time.monotonic()
    rig_status, _, rig_err = finish(rig, timeout=15)
    ctrl_status, ctrl_report, ctrl_err = finish(ctrl, timeout=15)
    assert time.monotonic() - t_stop < 10.0
    assert rig_status == 1 and "CAN bus" in rig_err and "lost" in rig_err
    assert ctrl_status == 1 and "bus lost" in ctrl_report["reason"]


def test_rig_starts_its_own_remote_server(tmp_path) -> None:
    """``flexlink rig --start-remote-server PORT``: the bus comes with the rig (127.0.0.1 only)."""
    import subprocess

    from hil_session import FLEXLINK
    from hil.bus import free_port
    from hil.lockstep import child_env

    port = free_port()
    rig = subprocess.Popen([*FLEXLINK, "rig", "--system", "flexlink1dof", "--mode", "lockstep", "--duration",
                            "0.2", "--start-remote-server", str(port)],
                           env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    procs = [rig]
    try:
        wait_for_rig_server(rig, port)
        ctrl = subprocess.Popen([*FLEXLINK, "controller", "--link", "can", "--controller", "dalpha",
                                 "--interface", "remote", "--channel", f"ws://127.0.0.1:{port}/"],
                                env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(ctrl)
        rig_status, rig_report, rig_err = finish(rig)
        ctrl_status, ctrl_report, _ = finish(ctrl)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()
    assert rig_status == 0 and ctrl_status == 0, rig_err
    assert f"ws://127.0.0.1:{port}/" in rig_err
    assert rig_report["steps"] == 201 and ctrl_report["steps"] == 201


# -- protocol version 2: the one-frame layouts, the FD layout, the udp_multicast transport -----------
def _quantized(system: str, law: str, duration: float):
    with Master(builtin_system(system)) as m:
        return m.run(QuantizingLawPort(make_law(law)), duration=duration)


def _frames_sent_by_rig(log) -> dict[str, int]:
    """Frames of a rig's log that the rig sent, by message name."""
    import can

    from hil.protocol import FrameCodec

    names = {m.frame_id: m.name for m in FrameCodec().db.messages}
    out: dict[str, int] = {}
    for msg in can.LogReader(str(log)):
        if not msg.is_rx and msg.arbitration_id in names:
            out[names[msg.arbitration_id]] = out.get(names[msg.arbitration_id], 0) + 1
    return out


@pytest.mark.parametrize("system,law,fd,frames", [
    ("flexlink1dof", "dalpha", False, {"FLX_Sensors1"}),   # classic, 1-DOF: one rig frame per step
    ("flexlink2dof", "foc", True, {"FLX_StepFD"}),          # CAN FD: one rig frame per step
    ("flexlink1dof", "dalpha", True, {"FLX_StepFD"}),
])
def test_one_frame_layouts_lockstep_match_in_process(session, system, law, fd, frames) -> None:
    """Two real processes over python-can-remote, lock-step: the applied commands are exactly the
    in-process run with the CAN scaling, and the rig sends one frame per step."""
    duration = 0.5
    extra = ["--fd"] if fd else []
    ctrl = session.controller(law, *extra)
    log = session.tmp / "rig.blf"
    rig = session.rig("lockstep", duration, "rig", system, "--log", str(log), *extra)
    rig_status, rig_report, rig_err = finish(rig)
    ctrl_status, ctrl_report, ctrl_err = finish(ctrl)
    assert rig_status == 0, rig_err
    assert ctrl_status == 0, ctrl_err
    n = int(round(duration / builtin_system(system).settings.step_size)) + 1
    assert rig_report["ok"] and ctrl_report["steps"] == n
    assert rig_report["layout"] == ctrl_report["layout"] == ("fd" if fd else "classic")
    assert rig_report["frames_per_step"] == 2
    assert rig_report["rejected_total"] == 0 and ctrl_report["rejected_total"] == 0
    over_can = load_run(session.tmp / "rig")
    quantized = _quantized(system, law, duration)
    assert over_can.columns == quantized.columns
    assert np.array_equal(over_can.data, quantized.data)
    sent = _frames_sent_by_rig(log)
    step_frames = {k: v for k, v in sent.items() if k not in ("FLX_RigHeartbeat", "FLX_Sync")}
    assert set(step_frames) == frames and all(v == n for v in step_frames.values()), sent
    # the classic timebase: before step 0 and then at most every 100 ms; none with FD
    assert ("FLX_Sync" in sent) is (not fd)


def test_layout_mismatch_between_processes_is_refused(session) -> None:
    """A classic rig and an FD controller: neither runs a step; both say why and exit non-zero."""
    ctrl = session.controller("dalpha", "--fd")
    rig = session.rig("lockstep", 0.5, "rig", "flexlink1dof")
    rig_status, _, rig_err = finish(rig)
    ctrl_status, ctrl_report, _ = finish(ctrl)
    assert rig_status == 1 and "layout" in rig_err and "--fd on both" in rig_err
    assert "Traceback" not in rig_err
    # whichever side saw the other's heartbeat first: its own PROTOCOL_MISMATCH or the peer's fault
    assert ctrl_status == 1 and ctrl_report["steps"] == 0
    assert "PROTOCOL_MISMATCH" in ctrl_report["code"] + ctrl_report["reason"], ctrl_report


@pytest.mark.parametrize("fd", [False, True], ids=["classic", "fd"])
def test_udp_multicast_loopback_lockstep(tmp_path, fd) -> None:
    """python-can's udp_multicast between two processes, kept on the loopback interface: the same
    bit-for-bit run (both layouts: it carries FD frames), and the group is joined on ``lo`` only
    while the session runs."""
    import socket
    import subprocess

    from hil_session import FLEXLINK
    from hil.bus import DEFAULT_MULTICAST_GROUP, free_port, igmp_devices
    from hil.lockstep import child_env

    port = free_port(socket.SOCK_DGRAM)
    bus = ["--interface", "udp_multicast", "--channel", DEFAULT_MULTICAST_GROUP, "--bus-option", f"port={port}",
           *(["--fd"] if fd else [])]
    procs = [subprocess.Popen([*FLEXLINK, "controller", "--link", "can", "--controller", "dalpha", *bus],
                              env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)]
    procs.append(subprocess.Popen([*FLEXLINK, "rig", "--system", "flexlink1dof", "--mode", "lockstep", "--duration",
                                   "0.5", "--out", str(tmp_path / "rig"), *bus],
                                  env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    joined: set[str] = set()
    try:
        deadline = time.monotonic() + 60
        while procs[1].poll() is None and time.monotonic() < deadline:
            joined.update(igmp_devices(DEFAULT_MULTICAST_GROUP))
            time.sleep(0.05)
        rig_status, rig_report, rig_err = finish(procs[1])
        ctrl_status, ctrl_report, ctrl_err = finish(procs[0])
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()
    assert rig_status == 0, rig_err
    assert ctrl_status == 0, ctrl_err
    assert joined == {"lo"}
    assert "on the loopback interface (TTL 0)" in rig_report["bus"] and ctrl_report["bus"] == rig_report["bus"]
    assert rig_report["layout"] == ctrl_report["layout"] == ("fd" if fd else "classic")
    assert np.array_equal(load_run(tmp_path / "rig").data, _quantized("flexlink1dof", "dalpha", 0.5).data)
