"""Frames injected into a live lock-step session are rejected, counted and never acted on."""

from __future__ import annotations

import can
import numpy as np
from cantools.autosar.end_to_end import compute_profile2_crc

from hil_session import finish
from quantizing_port import QuantizingLawPort
from cosim.builtin import builtin_system
from cosim.master import Master
from cosim.recording import load_run
from controller.registry import make_law
from hil.protocol import ANGLES, COMMAND, SYNC, FrameCodec, data_id, load_database


def test_injected_bad_frames_are_rejected_and_counted(session, server) -> None:
    db = load_database()
    ctrl = session.controller("foc")
    rig = session.rig("lockstep", 1.0)
    session.wait_for_step(50)
    with server.open() as bus:
        # a genuine Angles frame, sent again: repeated (or out-of-order) counter at the controller
        copy = None
        while copy is None:
            msg = bus.recv(2.0)
            assert msg is not None, "session ended before the injection"
            if msg.arbitration_id == db.get_message_by_name(ANGLES).frame_id:
                copy = msg
        bus.send(can.Message(arbitration_id=copy.arbitration_id, data=bytes(copy.data), is_extended_id=False))
        # torques with a flipped bit: bad CRC
        bad = bytearray(FrameCodec().encode("FLX_Torques", {"Step": 51, "Gamma1": 0.4, "Gamma2": -0.4}).data)
        bad[3] ^= 0x10
        bus.send(can.Message(arbitration_id=0x111, data=bad, is_extended_id=False))
        # a 5-byte SYNC: wrong length
        bus.send(can.Message(arbitration_id=db.get_message_by_name(SYNC).frame_id, data=b"\0" * 5,
                             is_extended_id=False))
        # a command of 10.4 V with a valid CRC: out of its DBC range, at the rig
        cmd = db.get_message_by_name(COMMAND)
        payload = bytearray(cmd.encode({"CRC": 0, "Counter": 5, "Q1": 10.4, "Q2": 0.0, "StepEcho": 0},
                                       strict=False))
        payload[0] = compute_profile2_crc(bytes(payload), data_id(cmd.frame_id, 5))
        bus.send(can.Message(arbitration_id=cmd.frame_id, data=payload, is_extended_id=False))
    rig_status, rig_report, rig_err = finish(rig)
    ctrl_status, ctrl_report, ctrl_err = finish(ctrl)
    assert rig_status == 0 and ctrl_status == 0, (rig_err, ctrl_err)
    c = ctrl_report["rejected"]
    assert c.get("FLX_Angles:repeated", 0) + c.get("FLX_Angles:sequence", 0) == 1, c
    assert c["FLX_Torques:crc"] == 1 and c["FLX_Sync:length"] == 1, c
    assert rig_report["rejected"] == {"FLX_Command:range": 1}
    # never acted on: the run equals the in-process run with the CAN scaling, bit for bit
    with Master(builtin_system("flexlink2dof")) as m:
        quantized = m.run(QuantizingLawPort(make_law("foc")), duration=1.0)
    assert np.array_equal(load_run(session.tmp / "rig").data, quantized.data)
