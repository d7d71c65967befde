"""Safety reactions of the rig port and the controller node, in one process on python-can's
virtual bus (no timing involved: lock-step mode, frames written by the test)."""

from __future__ import annotations

import threading
import uuid

import can
import numpy as np

from controller.registry import make_law
from hil.bus import LinkBus
from hil.can_controller import CanController
from hil.protocol import ANGLES, FAULT_CODES, RIG_FAULT, RIG_HEARTBEAT, STATES, SYNC, TORQUES, FrameCodec
from hil.rig import CanRigPort


def _pair() -> tuple[LinkBus, LinkBus]:
    channel = f"flx-{uuid.uuid4().hex[:8]}"
    return (LinkBus(can.Bus(interface="virtual", channel=channel)),
            LinkBus(can.Bus(interface="virtual", channel=channel)))


def test_rig_applies_zero_volts_when_a_sensor_leaves_its_range() -> None:
    rig_bus, probe = _pair()
    with rig_bus, probe:
        port = CanRigPort(rig_bus, ("theta1", "theta2", "Gamma1", "Gamma2"), ("q1", "q2"), 0.002, mode="lockstep")
        out = np.full(2, 7.0)
        port.exchange(0.0, np.array([1.6, 0.0, 0.0, 0.0]), out)  # 1.6 rad > pi/2
        assert np.all(out == 0.0) and port.safe_stopped_at == 0
        assert port.report.code == "OUT_OF_RANGE" and "Theta1" in port.report.reason
        rx = FrameCodec(node="Controller")
        frames = [rx.decode(m) for m in iter(lambda: probe.recv(0.05), None)]
        faults = [f for f in frames if f is not None and f.name == RIG_FAULT]
        assert faults and faults[0].values["Code"] == FAULT_CODES["OUT_OF_RANGE"]
        assert not [f for f in frames if f is not None and f.name in (ANGLES, SYNC)]  # nothing sent


def _run_controller(bus: LinkBus, law, sensor_timeout: float | None = None) -> tuple[dict, threading.Thread]:
    box: dict = {}
    ctrl = CanController(law, bus, sensor_timeout=sensor_timeout, start_timeout=5.0)
    t = threading.Thread(target=lambda: box.setdefault("report", ctrl.run()))
    t.start()
    return box, t


def test_controller_refuses_another_sample_time() -> None:
    ctrl_bus, rig_bus = _pair()
    with ctrl_bus, rig_bus:
        box, t = _run_controller(ctrl_bus, make_law("pd65"))  # Ts = 2 ms
        tx = FrameCodec()
        rig_bus.send(tx.encode(RIG_HEARTBEAT, {"State": STATES["READY"], "Rejected": 0, "Version": 2, "Layout": 0}))
        rig_bus.send(tx.encode(SYNC, {"Mode": 0, "Step": 0, "Period": 1000}))
        rig_bus.send(tx.encode(ANGLES, {"Step": 0, "Theta1": 0.0, "Theta2": 0.0}))
        rig_bus.send(tx.encode(TORQUES, {"Step": 0, "Gamma1": 0.0, "Gamma2": 0.0}))
        t.join(10)
        report = box["report"]
        assert not report.ok and report.code == "SAMPLE_TIME_MISMATCH"
        assert "1000 us" in report.reason and "2000 us" in report.reason
        assert "control law pd65 was designed for Ts = 2000 us" in report.reason  # names the law (issue 16)


def test_controller_stops_on_never_received_sensor_frames() -> None:
    ctrl_bus, rig_bus = _pair()
    with ctrl_bus, rig_bus:
        box, t = _run_controller(ctrl_bus, make_law("pd65"))
        tx = FrameCodec()
        rig_bus.send(tx.encode(RIG_HEARTBEAT, {"State": STATES["READY"], "Rejected": 0, "Version": 2, "Layout": 0}))
        rig_bus.send(tx.encode(SYNC, {"Mode": 0, "Step": 0, "Period": 2000}))
        rig_bus.send(tx.encode(TORQUES, {"Step": 0, "Gamma1": 0.0, "Gamma2": 0.0}))  # the SYNC, no angles before
        t.join(10)
        report = box["report"]
        assert not report.ok and report.code == "SENSOR_TIMEOUT" and report.steps == 0
        assert "FLX_Angles at SYNC 0: never received" in report.reason


def test_controller_stops_on_stale_sensor_frames() -> None:
    """SYNCs (the torque frames) keep coming every 0.4 s but the angle frames stop: held while
    younger than the 1 s timeout, then 0 V and the reason."""
    import time

    ctrl_bus, rig_bus = _pair()
    with ctrl_bus, rig_bus:
        box, t = _run_controller(ctrl_bus, make_law("pd65"), sensor_timeout=1.0)
        tx = FrameCodec()
        rig_bus.send(tx.encode(RIG_HEARTBEAT, {"State": STATES["READY"], "Rejected": 0, "Version": 2, "Layout": 0}))
        rig_bus.send(tx.encode(SYNC, {"Mode": 0, "Step": 0, "Period": 2000}))
        rig_bus.send(tx.encode(ANGLES, {"Step": 0, "Theta1": 0.0, "Theta2": 0.0}))
        for step in range(5):
            rig_bus.send(tx.encode(RIG_HEARTBEAT, {"State": STATES["RUNNING"], "Rejected": 0, "Version": 2,
                                                   "Layout": 0}))
            rig_bus.send(tx.encode(TORQUES, {"Step": step, "Gamma1": 0.0, "Gamma2": 0.0}))
            if not t.is_alive():
                break
            time.sleep(0.4)
        t.join(10)
        report = box["report"]
        assert not report.ok and report.code == "SENSOR_TIMEOUT"
        assert "FLX_Angles at SYNC 3" in report.reason and "s old (timeout 1.0 s)" in report.reason
        assert report.steps == 3  # steps 0, 1 (0.4 s old), 2 (0.8 s old); step 3: 1.2 s old
        assert report.extra["stale_sensor_sets"] == 2  # steps 1 and 2 used the angles of step 0
