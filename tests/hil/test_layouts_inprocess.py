"""Both layouts of protocol version 2 between the rig port and the controller node, in one process
on python-can's virtual bus (threads, lock-step: no timing involved): the step number across the
12-bit wrap of the classic frames, the frames sent per step, protocol and layout mismatches."""

from __future__ import annotations

import threading
import uuid

import can
import numpy as np
import pytest

from hil.bus import LinkBus
from hil.can_controller import CanController
from hil.protocol import (CTRL_HEARTBEAT, FAULT_CODES, LAYOUTS, RIG_FAULT, RIG_HEARTBEAT, STATES, STEP_FD, SYNC,
                          FrameCodec, step_layout)
from hil.rig import CanRigPort

VOLT_LSB = 2e-5


class ClockLaw:
    """A law whose commands are functions of t and of the measured values: q1 = t / 10 + theta1,
    q2 = -t / 10 (it shows which step and which sensors each command answered)."""

    name = "clock"

    def __init__(self, measured, commands, ts) -> None:
        self.measured, self.commands, self.sample_time = tuple(measured), tuple(commands), ts

    def reset(self) -> None:
        pass

    def step(self, t, measured, out) -> None:
        out[0] = t / 10 + measured[0]
        if len(out) > 1:
            out[1] = -t / 10


def _pair() -> tuple[LinkBus, LinkBus]:
    channel = f"flx-{uuid.uuid4().hex[:8]}"
    return (LinkBus(can.Bus(interface="virtual", channel=channel)),
            LinkBus(can.Bus(interface="virtual", channel=channel)))


class _Counting(LinkBus):
    """A LinkBus that counts the frames it sends, by id."""

    def __init__(self, bus) -> None:
        super().__init__(bus.bus)
        self.sent: dict[int, int] = {}

    def send(self, msg) -> None:
        self.sent[msg.arbitration_id] = self.sent.get(msg.arbitration_id, 0) + 1
        super().send(msg)


CASES = {
    "classic-2ch": (("theta1", "theta2", "Gamma1", "Gamma2"), ("q1", "q2"), "classic"),
    "classic-1ch": (("theta_m", "Gamma_c"), ("q",), "classic"),
    "fd-2ch": (("theta1", "theta2", "Gamma1", "Gamma2"), ("q1", "q2"), "fd"),
    "fd-1ch": (("theta_m", "Gamma_c"), ("q",), "fd"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_layout_lockstep_across_the_step_wrap(case: str) -> None:
    measured, commands, layout = CASES[case]
    ts, steps = 1e-3, 4200  # beyond 4096: the classic 12-bit step wraps once
    rig_bus, ctrl_bus = _pair()
    rig_bus = _Counting(rig_bus)
    with rig_bus, ctrl_bus:
        law = ClockLaw(measured, commands, ts)
        ctrl = CanController(law, ctrl_bus, start_timeout=10.0, layout=layout)
        box: dict = {}
        thread = threading.Thread(target=lambda: box.setdefault("report", ctrl.run()))
        thread.start()
        port = CanRigPort(rig_bus, measured, commands, ts, mode="lockstep", layout=layout)
        port.wait_for_controller(10.0)
        out = np.zeros(len(commands))
        got = np.zeros((steps, len(commands)))
        theta = (np.arange(steps) % 100) * (2 * np.pi / 200000) * 7  # whole encoder counts
        for k in range(steps):
            m = np.zeros(len(measured))
            m[0] = theta[k]
            port.exchange(k * ts, m, out)
            got[k] = out
        port.heartbeat("FINISHED", force=True)
        thread.join(20)
    report = box["report"]
    assert report.ok and report.steps == steps, report.reason
    assert port.report.ok and port.misses == 0 and port.late_commands == 0
    assert port.codec.counts.total == 0 and ctrl.codec.counts.total == 0
    t = np.arange(steps) * ts
    expect_q1 = np.round((t / 10 + theta) / VOLT_LSB) * VOLT_LSB
    assert np.array_equal(got[:, 0], expect_q1)  # every command answered its own step, bit for bit
    if len(commands) > 1:
        assert np.array_equal(got[:, 1], np.round((-t / 10) / VOLT_LSB) * VOLT_LSB)
    # frames sent by the rig: the layout's step frames once per step, the classic timebase at start
    # and at most once per heartbeat period
    lay = step_layout(layout, 2 if len(commands) > 1 else 1)
    codec = FrameCodec()
    ids = {name: codec.fast(name).frame_id for name in (*lay.rig_frames, SYNC, STEP_FD)}
    for name in lay.rig_frames:
        assert rig_bus.sent[ids[name]] == steps, name
    assert lay.frames_per_step == len(lay.rig_frames) + 1
    if layout == "classic":
        assert 1 <= rig_bus.sent[ids[SYNC]] <= 1 + steps
        assert ids[STEP_FD] not in rig_bus.sent
    else:
        assert ids[SYNC] not in rig_bus.sent
    assert report.extra["layout"] == layout and report.extra["stale_sensor_sets"] == 0


def test_controller_refuses_the_other_layout() -> None:
    """A classic controller seeing FD step frames (and vice versa, heartbeats): PROTOCOL_MISMATCH,
    no command sent, the reason says what to do."""
    ctrl_bus, rig_bus = _pair()
    with ctrl_bus, rig_bus:
        law = ClockLaw(("theta1", "theta2", "Gamma1", "Gamma2"), ("q1", "q2"), 2e-3)
        ctrl = CanController(law, ctrl_bus, start_timeout=5.0, layout="classic")
        box: dict = {}
        thread = threading.Thread(target=lambda: box.setdefault("report", ctrl.run()))
        thread.start()
        tx = FrameCodec()
        rig_bus.send(tx.encode(STEP_FD, {"Mode": 0, "Step": 0, "Period": 2000, "Theta1": 0.0, "Theta2": 0.0,
                                         "Gamma1": 0.0, "Gamma2": 0.0}))
        thread.join(10)
        rx = FrameCodec(node="Rig")
        frames = [rx.decode(m) for m in iter(lambda: rig_bus.recv(0.2), None)]
    report = box["report"]
    assert not report.ok and report.code == "PROTOCOL_MISMATCH" and report.steps == 0
    assert "FLX_StepFD (fd layout)" in report.reason and "--fd on both" in report.reason
    assert any(f is not None and f.name == "FLX_CtrlFault" and f.values["Code"] == FAULT_CODES["PROTOCOL_MISMATCH"]
               for f in frames)


@pytest.mark.parametrize("version,layout,match", [(1, "classic", "protocol version 1"), (2, "fd", "fd layout")])
def test_controller_refuses_another_protocol_version_or_layout(version, layout, match) -> None:
    ctrl_bus, rig_bus = _pair()
    with ctrl_bus, rig_bus:
        law = ClockLaw(("theta_m", "Gamma_c"), ("q",), 1e-3)
        ctrl = CanController(law, ctrl_bus, start_timeout=5.0)
        box: dict = {}
        thread = threading.Thread(target=lambda: box.setdefault("report", ctrl.run()))
        thread.start()
        tx = FrameCodec()
        rig_bus.send(tx.encode(RIG_HEARTBEAT, {"State": STATES["READY"], "Rejected": 0, "Version": version,
                                               "Layout": LAYOUTS[layout]}))
        thread.join(10)
    report = box["report"]
    assert not report.ok and report.code == "PROTOCOL_MISMATCH" and match in report.reason


def test_rig_refuses_a_controller_of_another_layout() -> None:
    rig_bus, probe = _pair()
    with rig_bus, probe:
        port = CanRigPort(rig_bus, ("theta_m", "Gamma_c"), ("q",), 1e-3, mode="lockstep", layout="classic")
        probe.send(FrameCodec().encode(CTRL_HEARTBEAT, {"State": STATES["READY"], "Rejected": 0, "Version": 2,
                                                        "Layout": LAYOUTS["fd"]}))
        from hil.errors import ProtocolError

        with pytest.raises(ProtocolError, match="controller runs the fd layout"):
            port.wait_for_controller(5.0)
        rx = FrameCodec(node="Controller")
        frames = [rx.decode(m) for m in iter(lambda: probe.recv(0.2), None)]
    assert any(f is not None and f.name == RIG_FAULT and f.values["Code"] == FAULT_CODES["PROTOCOL_MISMATCH"]
               for f in frames)


def test_controller_needs_both_channels_for_a_2dof_law() -> None:
    """A 2-DOF law on a rig sending one channel per step (FLX_Sensors1): PROTOCOL_MISMATCH."""
    ctrl_bus, rig_bus = _pair()
    with ctrl_bus, rig_bus:
        law = ClockLaw(("theta1", "theta2", "Gamma1", "Gamma2"), ("q1", "q2"), 1e-3)
        ctrl = CanController(law, ctrl_bus, start_timeout=5.0)
        box: dict = {}
        thread = threading.Thread(target=lambda: box.setdefault("report", ctrl.run()))
        thread.start()
        tx = FrameCodec()
        rig_bus.send(tx.encode(RIG_HEARTBEAT, {"State": STATES["READY"], "Rejected": 0, "Version": 2, "Layout": 0}))
        rig_bus.send(tx.encode(SYNC, {"Mode": 0, "Step": 0, "Period": 1000}))
        rig_bus.send(tx.encode("FLX_Sensors1", {"Step": 0, "Theta1": 0.0, "Gamma1": 0.0}))
        thread.join(10)
    report = box["report"]
    assert not report.ok and report.code == "PROTOCOL_MISMATCH" and "theta2" in report.reason


def test_rig_refuses_to_start_after_a_controller_fault() -> None:
    """The controller refused first (its READY heartbeat came before the rig joined the bus): the
    rig sees only the fault frame and says why instead of waiting for a heartbeat."""
    from hil.errors import ProtocolError
    from hil.protocol import CTRL_FAULT

    rig_bus, probe = _pair()
    with rig_bus, probe:
        port = CanRigPort(rig_bus, ("theta_m", "Gamma_c"), ("q",), 1e-3, mode="lockstep")
        probe.send(FrameCodec().encode(CTRL_FAULT, {"Code": FAULT_CODES["PROTOCOL_MISMATCH"], "Step": 0}))
        with pytest.raises(ProtocolError, match="PROTOCOL_MISMATCH before the start.*--fd on both"):
            port.wait_for_controller(5.0)
