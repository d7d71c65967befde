"""The DBC and the E2E codec: round trips at the range limits, every rejection reason counted."""

from __future__ import annotations

import math

import can
import pytest

from hil.e2e_monitor import CounterMonitor
from hil.errors import FrameRejected, ProtocolError
from hil.protocol import (ANGLES, COMMAND, SYNC, TORQUES, FrameCodec, data_id, load_database,
                          sensor_values)


def _limits_cases():
    db = load_database()
    for msg in db.messages:
        for which in ("min", "max", "zero"):
            yield msg.name, which


def _values(codec: FrameCodec, name: str, which: str) -> dict[str, float]:
    out = {}
    for sig in codec.spec(name).message.signals:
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
    assert len(msg.data) == 8
    frame = rx.decode(msg, now=0.0)
    assert frame is not None and frame.name == name
    for sig, v in values.items():
        scale = next(s.scale for s in tx.spec(name).message.signals if s.name == sig)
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
        f = rx.decode(tx.encode(ANGLES, {"Theta1": n * count, "Theta2": -n * count}), now=0.0)
        assert f.values["Theta1"] == pytest.approx(n * count, abs=1e-15)


def test_encode_refuses_out_of_range() -> None:
    tx = FrameCodec()
    with pytest.raises(ProtocolError, match="Q1"):
        tx.encode(COMMAND, {"Q1": 10.5, "Q2": 0.0, "StepEcho": 0})
    with pytest.raises(ProtocolError):
        tx.encode("FLX_Nothing", {})


def _good(tx: FrameCodec) -> can.Message:
    return tx.encode(TORQUES, {"Gamma1": 0.1, "Gamma2": -0.2})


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
    from cantools.autosar.end_to_end import compute_profile2_crc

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
    mon = CounterMonitor(max_lost=1)
    assert mon.check("X", 3, 0.0) == "ok"
    assert mon.check("X", 9, 0.1) == "sequence"      # sender restarted
    assert mon.check("X", 10, 0.2) == "jump"         # continues the new sequence: re-synchronised
    assert mon.check("X", 11, 0.3) == "ok"
    assert mon.check("X", 11 + 16 * 0, 0.3) == "repeated"
    assert mon.check("X", 12 % 16, 0.4) == "ok"
    assert not mon.stale("X", 0.45, 0.1)
    assert mon.stale("X", 0.55, 0.1)
    assert mon.stale("never", 0.0, 1.0)
    assert mon.counts.total == 2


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
    assert rig.decode(other.encode(ANGLES, {"Theta1": 0.0, "Theta2": 0.0}), now=0.0) is None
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
