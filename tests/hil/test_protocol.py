"""The DBC (protocol version 2) and the E2E codec: round trips at the range limits, every rejection
reason counted, for every frame of both layouts."""

from __future__ import annotations

import math

import can
import pytest

from hil.e2e_monitor import CounterMonitor
from hil.errors import FrameRejected, ProtocolError
from hil.protocol import (ANGLES, COMMAND, COMMAND_FD, SENSORS1, STEP_FD, SYNC, TORQUES, FrameCodec,
                          StepAssembler, data_id, extend_step, load_database, sensor_values, step_layout)
from hil.bus_time import frame_bits, step_bus_time


def _limits_cases():
    db = load_database()
    for msg in db.messages:
        for which in ("min", "max", "zero"):
            yield msg.name, which


def _values(codec: FrameCodec, name: str, which: str) -> dict[str, float]:
    out = {}
    for sig in codec.message(name).signals:
        if sig.name in ("CRC", "Counter"):
            continue
        lo, hi = codec.limits(name, sig.name)
        out[sig.name] = {"min": lo, "max": hi, "zero": min(max(0.0, lo), hi)}[which]
    return out


@pytest.mark.parametrize("name,which", list(_limits_cases()))
def test_round_trip_at_range_limits(name: str, which: str) -> None:
    tx, rx = FrameCodec(), FrameCodec()
    values = _values(tx, name, which)
    msg = tx.encode(name, values)
    message = tx.message(name)
    assert len(msg.data) == message.length == (8 if not message.is_fd else len(msg.data))
    assert msg.is_fd == message.is_fd
    frame = rx.decode(msg, now=0.0)
    assert frame is not None and frame.name == name
    for sig, v in values.items():
        scale = next(s.scale for s in tx.message(name).signals if s.name == sig)
        assert frame.values[sig] == pytest.approx(v, abs=scale / 2 + 1e-12), sig
    assert rx.counts.total == 0


def test_resolution_is_encoder_count_and_micro_newton_metre() -> None:
    db = load_database()
    angles = db.get_message_by_name(ANGLES)
    assert angles.get_signal_by_name("Theta1").scale == pytest.approx(2 * math.pi / (2000 * 100), rel=1e-15)
    torques = db.get_message_by_name(TORQUES)
    assert torques.get_signal_by_name("Gamma1").scale == 1e-6


def test_encoder_angle_is_exact_to_one_count() -> None:
    tx, rx = FrameCodec(), FrameCodec()
    count = 2 * math.pi / 200000
    for n in (-50000, -1, 0, 1, 12345, 50000):
        f = rx.decode(tx.encode(ANGLES, {"Step": 7, "Theta1": n * count, "Theta2": -n * count}), now=0.0)
        assert f.values["Theta1"] == pytest.approx(n * count, abs=1e-15)
        assert f.values["Theta2"] == pytest.approx(-n * count, abs=1e-15)


def test_encode_refuses_out_of_range() -> None:
    tx = FrameCodec()
    with pytest.raises(ProtocolError, match="Q1"):
        tx.encode(COMMAND, {"Q1": 10.5, "Q2": 0.0, "StepEcho": 0})
    with pytest.raises(ProtocolError):
        tx.encode("FLX_Nothing", {})


def _good(tx: FrameCodec) -> can.Message:
    return tx.encode(TORQUES, {"Step": 1, "Gamma1": 0.1, "Gamma2": -0.2})


def test_bad_crc_rejected_and_counted() -> None:
    tx, rx = FrameCodec(), FrameCodec()
    msg = _good(tx)
    msg.data[4] ^= 0x01
    with pytest.raises(FrameRejected) as err:
        rx.decode(msg, now=0.0)
    assert err.value.reason == "crc"
    assert rx.counts.rejected[(TORQUES, "crc")] == 1
    assert rx.decode(_good(tx), now=0.0) is not None  # the next good one passes


@pytest.mark.parametrize("length", [7, 9, 0])
def test_wrong_length_rejected(length: int) -> None:
    tx, rx = FrameCodec(), FrameCodec()
    data = bytes(_good(tx).data)
    data = (data + b"\0\0")[:length]
    with pytest.raises(FrameRejected) as err:
        rx.decode(can.Message(arbitration_id=0x111, data=data, is_extended_id=False), now=0.0)
    assert err.value.reason == "length"
    assert rx.counts.by_reason() == {"length": 1}


def test_out_of_range_with_valid_crc_rejected() -> None:
    """A frame built by a broken sender: raw value beyond the DBC range, CRC correct."""
    db = load_database()
    tx, rx = FrameCodec(), FrameCodec()
    msg = db.get_message_by_name(COMMAND)
    payload = bytearray(msg.encode({"CRC": 0, "Counter": 0, "Q1": 10.4, "Q2": 0.0, "StepEcho": 0},
                                   strict=False))
    from cantools.autosar.end_to_end import compute_profile2_crc  # the reference, not our table

    payload[0] = compute_profile2_crc(bytes(payload), data_id(msg.frame_id, 0))
    with pytest.raises(FrameRejected, match=r"Q1 = 10.4.*\[-10, 10\]") as err:
        rx.decode(can.Message(arbitration_id=msg.frame_id, data=payload, is_extended_id=False), now=0.0)
    assert err.value.reason == "range"
    assert rx.counts.total == 1
    del tx


def test_repeated_and_out_of_order_counters_rejected() -> None:
    tx, rx = FrameCodec(), FrameCodec()
    frames = [_good(tx) for _ in range(6)]  # counters 0..5
    assert rx.decode(frames[0], now=0.0).status == "ok"
    assert rx.decode(frames[1], now=0.0).status == "ok"
    with pytest.raises(FrameRejected) as err:
        rx.decode(frames[1], now=0.0)  # repeated
    assert err.value.reason == "repeated"
    assert rx.decode(frames[3], now=0.0).status == "jump"  # one lost: accepted, counted
    with pytest.raises(FrameRejected) as err:
        rx.decode(frames[0], now=0.0)  # old frame replayed
    assert err.value.reason == "sequence"
    assert rx.decode(frames[4], now=0.0).status == "ok"  # the reference was not shifted
    assert rx.counts.by_reason() == {"repeated": 1, "sequence": 1}
    assert rx.counts.lost[TORQUES] == 1


def test_counter_monitor_resync_and_stale() -> None:
    """A sender that restarted: its new sequence is followed after 1 + SyncCounterInit (2) rejected
    frames (E2E profile 2: WRONGSEQUENCE, SYNC, SYNC, then OK)."""
    mon = CounterMonitor(max_lost=1)
    assert mon.check("X", 3, 0.0) == "ok"
    assert mon.check("X", 9, 0.1) == "sequence"      # sender restarted
    assert mon.check("X", 10, 0.2) == "sync"         # continues the new sequence: being proven
    assert mon.check("X", 11, 0.3) == "sync"
    assert mon.check("X", 12, 0.35) == "ok"          # re-synchronised
    assert mon.check("X", 12, 0.36) == "repeated"
    assert mon.check("X", 13, 0.4) == "ok"
    assert not mon.stale("X", 0.45, 0.1)
    assert mon.stale("X", 0.55, 0.1)
    assert mon.stale("never", 0.0, 1.0)
    assert mon.counts.by_reason() == {"sequence": 1, "sync": 2, "repeated": 1}
    assert mon.invalid is None  # sync frames are not E2E state machine errors


def test_counter_wraps() -> None:
    tx, rx = FrameCodec(), FrameCodec()
    for i in range(40):
        assert rx.decode(tx.encode(SYNC, {"Mode": 0, "Step": i, "Period": 2000}), now=0.0).values["Step"] == i
    assert rx.counts.total == 0


def test_unknown_frames_ignored() -> None:
    rx = FrameCodec()
    assert rx.decode(can.Message(arbitration_id=0x7FF, data=b"\0" * 8, is_extended_id=False)) is None
    assert rx.decode(can.Message(arbitration_id=0x110, data=b"\0" * 8, is_extended_id=True)) is None
    assert rx.counts.total == 0


def test_sensor_mapping_1dof_and_unknown() -> None:
    frames = sensor_values(("theta_m", "Gamma_c"), (0.1, 0.2))
    assert frames[ANGLES] == {"Theta1": 0.1, "Theta2": 0.0}
    assert frames[TORQUES] == {"Gamma1": 0.2, "Gamma2": 0.0}
    with pytest.raises(ProtocolError, match="phi1"):
        sensor_values(("phi1",), (0.0,))


def test_node_ignores_frames_it_sends_itself() -> None:
    rig = FrameCodec(node="Rig")
    other = FrameCodec()
    assert rig.decode(other.encode(ANGLES, {"Step": 0, "Theta1": 0.0, "Theta2": 0.0}), now=0.0) is None
    assert rig.decode(other.encode(COMMAND, {"Q1": 1.0, "Q2": 0.0, "StepEcho": 3}), now=0.0).values["Q1"] == 1.0
    with pytest.raises(ProtocolError, match="node"):
        FrameCodec(node="Robot")


def test_crc_is_crc8_autosar_over_bytes_1_to_7_and_data_id() -> None:
    """The documented formula, re-derived with a plain bitwise CRC-8 (poly 0x2F, init/xor 0xFF)."""

    def crc8(data: bytes) -> int:
        crc = 0xFF
        for b in data:
            crc ^= b
            for _ in range(8):
                crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        return crc ^ 0xFF

    assert crc8(b"123456789") == 0xDF  # the CRC-8/AUTOSAR check value
    tx = FrameCodec()
    for _ in range(17):
        msg = tx.encode(COMMAND, {"Q1": -3.3, "Q2": 9.99, "StepEcho": 200})
        counter = msg.data[1] & 0x0F
        assert msg.data[0] == crc8(bytes(msg.data[1:8]) + bytes([(0x120 + 0x11 * counter) & 0xFF]))


# -- protocol version 2: the layouts ---------------------------------------------------------------
def test_dbc_is_version_2_with_the_documented_layouts() -> None:
    db = load_database()
    assert db.version == "flexlink-cosim 2"
    frames = {m.name: m for m in db.messages}
    # classic frames: 8 bytes; FD frames: 20 (step) and 12 (command) bytes, flagged FD
    assert all(m.length == 8 and not m.is_fd for n, m in frames.items() if n not in (STEP_FD, COMMAND_FD))
    assert frames[STEP_FD].is_fd and frames[STEP_FD].length == 20
    assert frames[COMMAND_FD].is_fd and frames[COMMAND_FD].length == 12
    # the sensor resolution of version 1 is kept: one encoder count, 1 uN.m, 20 uV, same ranges
    for name in (ANGLES, SENSORS1, STEP_FD):
        theta = frames[name].get_signal_by_name("Theta1")
        assert theta.length == 18 and theta.scale == pytest.approx(2 * math.pi / 200000, rel=1e-15)
        assert theta.maximum == pytest.approx(math.pi / 2)
    for name in (TORQUES, SENSORS1, STEP_FD):
        gamma = frames[name].get_signal_by_name("Gamma1")
        assert gamma.length == 20 and gamma.scale == 1e-6 and gamma.maximum == 0.5
    for name in (COMMAND, COMMAND_FD):
        q = frames[name].get_signal_by_name("Q1")
        assert q.length == 20 and q.scale == 2e-5 and q.maximum == 10
    assert frames[STEP_FD].get_signal_by_name("Step").length == 32
    assert frames[COMMAND_FD].get_signal_by_name("StepEcho").length == 32
    for name in (ANGLES, TORQUES, SENSORS1):
        assert frames[name].get_signal_by_name("Step").length == 12
    assert frames[COMMAND].get_signal_by_name("StepEcho").length == 12


def test_frames_per_step_and_bus_time() -> None:
    assert step_layout("classic", 2).rig_frames == (ANGLES, TORQUES)
    assert step_layout("classic", 1).rig_frames == (SENSORS1,)
    assert step_layout("fd", 1).rig_frames == step_layout("fd", 2).rig_frames == (STEP_FD,)
    assert [step_layout(lay, ch).frames_per_step for lay, ch in (("classic", 2), ("classic", 1), ("fd", 2))] \
        == [3, 2, 2]
    assert frame_bits(8) == (135, 0)  # the worst-case classic frame of docs/can_protocol.md
    nominal, data = frame_bits(20, fd=True)
    assert nominal == 35 and data == 238
    # 1-DOF classic: two frames of 135 bits at 1 Mbit/s
    assert step_bus_time(step_layout("classic", 1), 1e6) == pytest.approx(270e-6)
    assert step_bus_time(step_layout("classic", 2), 500e3) == pytest.approx(810e-6)
    with pytest.raises(ValueError):
        frame_bits(10, fd=True)


def test_extend_step_across_the_wrap() -> None:
    assert extend_step(0, 0) == 0
    assert extend_step(4095, 4095) == 4095
    assert extend_step(4096, 0) == 4096
    assert extend_step(4094, 1) == 4097            # two steps lost across the wrap
    assert extend_step(5000, 5000 % 4096 - 1) is None  # one behind: an old frame
    assert extend_step(10, 10 + 2047) == 10 + 2047
    assert extend_step(10, 10 + 2048) is None


def test_step_assembler_classic_and_fd() -> None:
    tx, rx = FrameCodec(), FrameCodec(node="Controller")
    asm = StepAssembler()
    feed = lambda m: asm.feed(rx.decode_fast(m, 0.0))  # noqa: E731
    assert feed(tx.encode(SENSORS1, {"Step": 1, "Theta1": 0.1, "Gamma1": 0.01})) is None  # no timebase yet
    assert feed(tx.encode(SYNC, {"Mode": 1, "Step": 8190, "Period": 1000})) is None
    assert feed(tx.encode(SENSORS1, {"Step": 8190 % 4096, "Theta1": 0.2, "Gamma1": 0.02})) == 8190
    assert feed(tx.encode(SENSORS1, {"Step": 8191 % 4096, "Theta1": 0.3, "Gamma1": 0.03})) == 8191
    assert feed(tx.encode(SENSORS1, {"Step": 8192 % 4096, "Theta1": 0.4, "Gamma1": 0.04})) == 8192  # wrap
    assert asm.sensors[0] == pytest.approx(0.4, abs=2e-5) and asm.seen == [True, False, True, False]
    fd = StepAssembler()
    msg = tx.encode(STEP_FD, {"Mode": 0, "Step": 123456789, "Period": 2000, "Theta1": 0.5, "Theta2": -0.5,
                              "Gamma1": 0.1, "Gamma2": -0.1})
    assert fd.feed(rx.decode_fast(msg, 0.0)) == 123456789 and fd.period_us == 2000 and fd.layout == "fd"


@pytest.mark.parametrize("name", [ANGLES, TORQUES, SENSORS1, STEP_FD, COMMAND, COMMAND_FD])
def test_new_layout_frames_rejected_and_counted(name: str) -> None:
    """Every check on the frames of version 2: length, CRC, range (an 18-bit angle field holds
    values beyond +-pi/2: refused), alive counter."""
    db = load_database()
    message = db.get_message_by_name(name)
    tx, rx = FrameCodec(), FrameCodec()
    values = {s: max(0.0, tx.limits(name, s)[0]) for s in tx.fast(name).signals}
    good = [tx.encode(name, values) for _ in range(3)]
    assert rx.decode(good[0], now=0.0).status == "ok"
    short = can.Message(arbitration_id=message.frame_id, data=bytes(good[1].data)[:-1], is_extended_id=False,
                        is_fd=message.is_fd)
    bad_crc = can.Message(arbitration_id=message.frame_id, data=bytearray(good[1].data), is_extended_id=False,
                          is_fd=message.is_fd)
    bad_crc.data[message.length - 1] ^= 0x80
    for frame, reason in ((short, "length"), (bad_crc, "crc"), (good[0], "repeated")):
        with pytest.raises(FrameRejected) as err:
            rx.decode(frame, now=0.0)
        assert err.value.reason == reason
    # a raw value beyond its DBC range, with a valid CRC
    big = {s.name: (s.maximum + 3 * s.scale if s.scale != 1 else max(0, s.minimum)) for s in message.signals}
    # (3 LSB beyond the range)
    big.update(CRC=0, Counter=1)
    payload = bytearray(message.encode(big, strict=False))
    from cantools.autosar.end_to_end import compute_profile2_crc

    payload[0] = compute_profile2_crc(bytes(payload), data_id(message.frame_id, 1))
    with pytest.raises(FrameRejected) as err:
        rx.decode(can.Message(arbitration_id=message.frame_id, data=payload, is_extended_id=False,
                              is_fd=message.is_fd), now=0.0)
    assert err.value.reason == "range"
    assert rx.decode(good[1], now=0.0).status == "ok"  # the genuine next frame still passes
    assert rx.counts.rejected == {(name, "length"): 1, (name, "crc"): 1, (name, "repeated"): 1, (name, "range"): 1}
