"""The E2E profile 2 receiver (hil.e2e_monitor) and the DBC's E2E attributes (hil.dbc).

docs/can_protocol.md, rules E2E-3 (alive counter), E2E-5 (receiver state machine), E2E-6 (E2E
state machine window) and E2E-2 (CRC from the DBC's attributes)."""

from __future__ import annotations

import can
import cantools
import pytest
from cantools.autosar.end_to_end import check_profile2_crc, compute_profile2_crc

from hil.dbc import DBC_PATH, attach_e2e, data_id, e2e_data_ids, load_database
from hil.e2e_monitor import CounterMonitor
from hil.errors import FrameRejected
from hil.protocol import TORQUES, FrameCodec


def _torques(tx: FrameCodec, step: int) -> can.Message:
    return tx.encode(TORQUES, {"Step": step, "Gamma1": step * 1e-3, "Gamma2": 0.0})


def test_two_consecutive_replayed_old_frames_shift_nothing() -> None:
    """The sequence of issue 14: genuine frames with counters 0..4, then the genuine frames of
    counters 1 and 2 replayed back to back, then the next genuine frame (counter 5). Before the
    fix the second replayed frame was accepted ("alive counter re-synchronised at 2 (was 4)") and
    the genuine frame 5 rejected."""
    tx, rx = FrameCodec(), FrameCodec(node="Controller")
    genuine = [_torques(tx, k) for k in range(8)]          # counters 0..7
    copies = [can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data), is_extended_id=False)
              for m in genuine]
    for k in range(5):
        assert rx.decode(copies[k], now=k).values["Step"] == k
    reasons = []
    for old in (copies[1], copies[2]):                      # two consecutive replayed old frames
        with pytest.raises(FrameRejected) as err:
            rx.decode(old, now=5.0)
        reasons.append(err.value.reason)
    assert reasons == ["sequence", "sync"]                  # the second one is NOT accepted
    for k in (5, 6, 7):                                     # the genuine frames go on being accepted
        frame = rx.decode(copies[k], now=6.0 + k)
        assert frame is not None and frame.values["Step"] == k and frame.status == "ok"
    assert rx.counts.by_reason() == {"sequence": 1, "sync": 1}
    assert rx.monitor.invalid is None


def test_replayed_frames_between_genuine_ones_never_shift_the_reference() -> None:
    mon = CounterMonitor()
    assert mon.check("X", 0, 0.0) == "ok"
    got = []
    for c in range(1, 40):
        got.append(mon.check("X", c % 16, 0.0))               # genuine
        if c % 5 == 0:
            got.append(mon.check("X", (c - 6) % 16, 0.0))     # one old frame replayed now and then
    assert got.count("sequence") == 7 and "sync" not in got
    assert [s for s in got if s != "sequence"] == ["ok"] * 39


def test_max_delta_counter_and_restarted_sender() -> None:
    """MaxDeltaCounterInit = 2: one lost frame is accepted (counted lost), two are a wrong
    sequence; a sender whose counter restarted is followed from its 4th frame (WRONGSEQUENCE,
    SyncCounterInit = 2 SYNC frames, then OK), whatever its first counter."""
    for first in range(16):
        mon = CounterMonitor(max_lost=1, sync_counter=2)
        assert mon.check("X", 7, 0.0) == "ok"
        assert mon.check("X", 9, 0.0) == "jump" and mon.counts.lost["X"] == 1
        statuses = [mon.check("X", (first + i) % 16, 0.0) for i in range(6)]
        delta = (first - 9) % 16
        accepted = [s in ("ok", "jump") for s in statuses]
        first_ok = accepted.index(True)
        assert all(accepted[first_ok:]), (first, statuses)
        if 1 <= delta <= 2:        # the new sequence happens to continue the old one
            assert first_ok == 0
        elif delta >= 3 and delta <= 16 - 3:  # clearly another sequence: exactly profile 2's cost
            assert statuses[:4] == ["sequence", "sync", "sync", "ok"], (first, statuses)
        else:                      # it runs into the old reference's window on its way: sooner
            assert 1 <= first_ok <= 3, (first, statuses)


def test_sync_counter_zero_follows_from_the_second_frame() -> None:
    mon = CounterMonitor(sync_counter=0)
    assert [mon.check("X", c, 0.0) for c in (0, 1, 8, 9, 10)] == ["ok", "ok", "sequence", "ok", "ok"]


def test_two_senders_of_one_id_make_it_invalid() -> None:
    """Two senders of the same id, interleaved: the E2E state machine goes INVALID after 3
    rejected frames among the last 16 (rule E2E-6: the node stops with E2E_ERROR)."""
    mon = CounterMonitor()
    a, b = 0, 9
    for _ in range(3):
        mon.check("FLX_Command", a, 0.0)
        mon.check("FLX_Command", b, 0.0)
        a, b = (a + 1) % 16, (b + 1) % 16
    assert mon.invalid == "FLX_Command"
    assert "second sender of FLX_Command" in mon.invalid_reason and "3 of its last" in mon.invalid_reason
    # the same two senders with counters one apart: repeated frames instead
    mon = CounterMonitor()
    for c in range(4):
        mon.check("FLX_Command", c, 0.0)
        mon.check("FLX_Command", c, 0.0)
    assert mon.invalid == "FLX_Command" and "repeated 3" in mon.invalid_reason


def test_crc_and_length_errors_count_in_the_state_machine() -> None:
    tx, rx = FrameCodec(), FrameCodec(node="Controller")
    for i in range(3):
        bad = _torques(tx, i)
        bad.data[5] ^= 0x40
        with pytest.raises(FrameRejected):
            rx.decode(bad, now=0.0)
        assert (rx.monitor.invalid is None) == (i < 2)
    assert rx.monitor.invalid == TORQUES


# -- the DBC carries the E2E configuration (rule E2E-2) ----------------------------------------------
def test_cantools_computes_the_crc_from_the_message() -> None:
    """With the DBC's attributes attached, ``compute_profile2_crc(payload, message)`` is our CRC
    for every message and every counter value (before, it returned None)."""
    plain = cantools.database.load_file(str(DBC_PATH))
    assert compute_profile2_crc(bytes(8), plain.get_message_by_name(TORQUES)) is None  # cantools alone
    db = load_database()
    tx = FrameCodec()
    for message in db.messages:
        assert e2e_data_ids(message) == [data_id(message.frame_id, c) for c in range(16)]
        assert message.autosar.e2e.category == "P02"
        values = {s: max(0.0, tx.limits(message.name, s)[0]) for s in tx.fast(message.name).signals}
        for _ in range(16):
            msg = tx.encode(message.name, values)
            assert compute_profile2_crc(bytes(msg.data), message) == msg.data[0], message.name
            assert check_profile2_crc(bytes(msg.data), message)
    # attach_e2e works on a database loaded by cantools itself
    attach_e2e(plain)
    msg = FrameCodec().encode(TORQUES, {"Step": 3, "Gamma1": 0.25, "Gamma2": -0.25})
    assert compute_profile2_crc(bytes(msg.data), plain.get_message_by_name(TORQUES)) == msg.data[0]


def test_dbc_e2e_attributes_are_checked(tmp_path) -> None:
    from hil.errors import ProtocolError

    text = DBC_PATH.read_text()
    bad = tmp_path / "bad.dbc"
    bad.write_text(text.replace('BO_ 288 "0x20,0x31,', 'BO_ 288 "0x20,0x32,'))
    with pytest.raises(ProtocolError, match="FLX_Command: E2E_DataIDs .* do not follow"):
        load_database(bad)
    missing = tmp_path / "missing.dbc"
    missing.write_text("\n".join(line for line in text.splitlines() if not line.startswith('BA_ "E2E_DataIDs" BO_ 128')))
    with pytest.raises(ProtocolError, match="FLX_RigFault: no E2E_DataIDs attribute"):
        load_database(missing)
