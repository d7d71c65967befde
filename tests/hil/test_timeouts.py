"""Timeouts in periods or in time (`hil.timeouts`) and their documented defaults (issue 14)."""

from __future__ import annotations

import pytest

from hil.errors import ProtocolError
from hil.timeouts import (HEARTBEAT_TIMEOUT_S, REALTIME_TIMEOUT_S, Timeout, default_data_timeout, heartbeat_timeout,
                          parse_timeout)


@pytest.mark.parametrize("text,periods_at_2ms,seconds_at_2ms", [
    ("25p", 25, 0.05), ("25periods", 25, 0.05), ("1period", 1, 0.002), ("50ms", 25, 0.05), ("0.05s", 25, 0.05),
    ("0.05", 25, 0.05), (0.05, 25, 0.05), ("0.051", 26, 0.051), ("1e-3", 1, 1e-3),
])
def test_forms(text, periods_at_2ms: int, seconds_at_2ms: float) -> None:
    t = parse_timeout(text)
    assert t.in_periods(0.002) == periods_at_2ms
    assert t.in_seconds(0.002) == pytest.approx(seconds_at_2ms)


@pytest.mark.parametrize("bad", ["", "p", "3x", "-1", "0", "0ms", "inf", "nan", "2.5p", True])
def test_bad_values_name_the_option(bad) -> None:
    with pytest.raises(ProtocolError, match="--command-timeout"):
        parse_timeout(bad, "--command-timeout")


def test_defaults() -> None:
    assert REALTIME_TIMEOUT_S == 0.2 and HEARTBEAT_TIMEOUT_S == 0.5
    assert default_data_timeout("realtime", 0.002) == Timeout(seconds=0.2)       # 100 periods at 500 Hz
    assert default_data_timeout("realtime", 0.002).in_periods(0.002) == 100
    assert default_data_timeout("realtime", 0.1) == Timeout(seconds=pytest.approx(0.3))  # at least 3 periods
    assert default_data_timeout("lockstep", 0.002) == Timeout(seconds=2.0)
    assert heartbeat_timeout(None, 0.2, 0.002) == 0.5
    assert heartbeat_timeout(None, 2.0, 0.002) == 2.0            # never below the data timeout by default
    assert heartbeat_timeout("50p", 2.0, 0.002) == pytest.approx(0.1)  # given: as given
