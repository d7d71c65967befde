"""The generated per-step codec (hil/fastcodec.py) against cantools, the reference, on every
message of the DBC: byte-identical frames for random in-range values, identical decoding of any
payload, the CRC table equal to cantools' profile 2 CRC."""

from __future__ import annotations

import math

import can
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.errors import FrameRejected, ProtocolError
from hil.fastcodec import CRC8_TABLE, profile2_crc
from hil.protocol import FrameCodec, data_id, load_database

DB = load_database()
MESSAGES = [m.name for m in DB.messages]
SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _signal_strategy(sig):
    if sig.scale == 1 and sig.offset == 0:
        return st.integers(int(sig.minimum), int(sig.maximum))
    return st.floats(min_value=sig.minimum, max_value=sig.maximum, allow_nan=False, allow_infinity=False)


def _values_strategy(message):
    sigs = [s for s in message.signals if s.name not in ("CRC", "Counter")]
    return st.fixed_dictionaries({s.name: _signal_strategy(s) for s in sigs})


def _cantools_frame(message, values, counter) -> bytes:
    payload = bytearray(message.encode({**values, "CRC": 0, "Counter": counter}, scaling=True, padding=False,
                                       strict=True))
    payload[0] = compute_profile2_crc(bytes(payload), data_id(message.frame_id, counter))
    return bytes(payload)


@pytest.mark.parametrize("name", MESSAGES)
def test_encode_is_byte_identical_to_cantools(name: str) -> None:
    message = DB.get_message_by_name(name)
    codec = FrameCodec(DB)
    fast = codec.fast(name)

    @SETTINGS
    @given(values=_values_strategy(message), counter=st.integers(0, 15))
    def check(values, counter):
        buf = bytearray(message.length)
        fast.encode_into(buf, counter, *[values[s] for s in fast.signals])
        assert bytes(buf) == _cantools_frame(message, values, counter)

    check()


@pytest.mark.parametrize("name", MESSAGES)
def test_decode_identical_to_cantools(name: str) -> None:
    """In-range frames decode to cantools' physical values exactly; any payload to its raw values,
    with the same range verdict and the same CRC."""
    message = DB.get_message_by_name(name)
    fast = FrameCodec(DB).fast(name)

    @SETTINGS
    @given(values=_values_strategy(message), counter=st.integers(0, 15))
    def in_range(values, counter):
        data = _cantools_frame(message, values, counter)
        ref = message.decode(data, decode_choices=False, scaling=True)
        out = [None] * len(fast.signals)
        assert fast.decode_into(data, out) == -1
        assert out == [ref[s] for s in fast.signals]
        assert all(type(o) is type(ref[s]) for o, s in zip(out, fast.signals))
        assert fast.crc(data, counter) == data[0]

    @SETTINGS
    @given(data=st.binary(min_size=message.length, max_size=message.length))
    def any_payload(data):
        raw = message.decode(data, decode_choices=False, scaling=False)
        assert list(fast.decode_raw(data)) == [raw[s] for s in fast.signals]
        out = [None] * len(fast.signals)
        bad = fast.decode_into(data, out)
        sigs = [message.get_signal_by_name(s) for s in fast.signals]
        first_bad = next((i for i, s in enumerate(sigs)
                          if raw[s.name] < round(s.minimum / s.scale) or raw[s.name] > round(s.maximum / s.scale)), -1)
        assert bad == first_bad
        counter = data[1] & 0x0F
        assert fast.crc(data, counter) == compute_profile2_crc(data, data_id(message.frame_id, counter))

    in_range()
    any_payload()


def test_crc_table_is_crc8_autosar() -> None:
    assert len(CRC8_TABLE) == 256 and CRC8_TABLE[1] == 0x2F
    assert profile2_crc(b"\0" + b"123456789"[:-1], ord("9")) == 0xDF  # check value over "123456789"

    @SETTINGS
    @given(data=st.binary(min_size=2, max_size=64), did=st.integers(0, 255))
    def same(data, did):
        assert profile2_crc(data, did) == compute_profile2_crc(data, did)

    same()


def test_values_beyond_the_range_refused_like_cantools() -> None:
    """cantools' strict check (the DBC limits widened by 1e-6 of the scale; a value rounding to one
    of a signal's choices passes) is the fast codec's: same refusals, same bytes otherwise."""
    codec = FrameCodec(DB)
    refused = 0
    for message in DB.messages:
        fast = codec.fast(message.name)
        base = {s: codec.limits(message.name, s)[0] for s in fast.signals}
        for sig in fast.signals:
            s = message.get_signal_by_name(sig)
            tol = 1e-6 * s.scale
            for v in (s.maximum + 2 * tol + 1e-9 * abs(s.maximum), s.minimum - 2 * tol - 1e-9 * abs(s.minimum),
                      s.maximum + 0.5 * tol, s.minimum - 0.5 * tol, s.minimum, s.maximum,
                      math.inf, -math.inf, math.nan):
                values = dict(base, **{sig: v})
                buf = bytearray(message.length)
                try:
                    reference = _cantools_frame(message, values, 3)
                except Exception:  # noqa: BLE001 - cantools raises EncodeError or ValueError (NaN)
                    reference = None
                if reference is None:
                    with pytest.raises(ProtocolError, match=sig):
                        fast.encode_into(buf, 3, *[values[n] for n in fast.signals])
                    refused += 1
                else:
                    fast.encode_into(buf, 3, *[values[n] for n in fast.signals])
                    assert bytes(buf) == reference, (message.name, sig, v)
    assert refused > 100


def test_tx_frame_reuses_one_message_and_counts() -> None:
    codec, rx = FrameCodec(DB), FrameCodec(DB, node="Rig")
    tx = codec.tx("FLX_Command")
    first = tx.encode(11, 1.0, -1.0)
    assert tx.encode(12, 2.0, -2.0) is first  # the same can.Message, re-encoded in place
    assert first.data[1] & 0x0F == 1
    got = rx.decode_fast(first, now=0.0)
    assert got is not None and got.values == [12, 2.0, -2.0]
    # a frame refused for its range leaves the counter alone
    with pytest.raises(ProtocolError):
        tx.encode(13, 11.0, 0.0)
    assert tx.counter == 2
    # FD frames are FD on the wire
    fd = codec.tx("FLX_StepFD").encode(1, 123456, 1000, 0.1, -0.1, 0.01, -0.01)
    assert fd.is_fd and fd.bitrate_switch and len(fd.data) == 20


def test_rejected_frame_keeps_the_last_accepted_values() -> None:
    tx, rx = FrameCodec(DB), FrameCodec(DB)
    good = tx.encode("FLX_Sensors1", {"Step": 1, "Theta1": 0.5, "Gamma1": 0.25})
    assert rx.decode(good, now=0.0).values["Theta1"] == pytest.approx(0.5, abs=2e-5)
    bad = tx.encode("FLX_Sensors1", {"Step": 2, "Theta1": -0.5, "Gamma1": -0.25})
    bad.data[5] ^= 0x40
    with pytest.raises(FrameRejected):
        rx.decode(bad, now=0.0)
    assert rx.rx("FLX_Sensors1").get("Theta1") == pytest.approx(0.5, abs=2e-5)
    with pytest.raises(FrameRejected):
        rx.decode_fast(can.Message(arbitration_id=0x112, data=bytes(7), is_extended_id=False), now=0.0)
    assert rx.rx("FLX_Sensors1").get("Gamma1") == pytest.approx(0.25, abs=1e-6)
    # a valid frame rejected for its counter (a replay of the accepted one) changes nothing either
    replay = tx.encode("FLX_Sensors1", {"Step": 3, "Theta1": 1.0, "Gamma1": 0.4})
    replay.data[1] = (replay.data[1] & 0xF0) | good.data[1] & 0x0F  # the accepted frame's counter ...
    replay.data[0] = rx.fast("FLX_Sensors1").crc(replay.data, replay.data[1] & 0x0F)  # ... with a valid CRC
    with pytest.raises(FrameRejected) as err:
        rx.decode_fast(replay, now=0.0)
    assert err.value.reason == "repeated"
    assert rx.rx("FLX_Sensors1").get("Theta1") == pytest.approx(0.5, abs=2e-5)
