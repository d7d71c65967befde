"""Timeouts of the CAN link, given in periods or in time, and their defaults.

A timeout on the command line or in the API is ``"3p"`` / ``"3periods"`` (sampling periods),
``"40ms"``, ``"0.04s"`` or a bare number of seconds (``0.04``); `parse_timeout` reads all of them
into a `Timeout`, which each node converts to what it counts: the rig counts its command timeout in
periods (consecutive steps whose command did not arrive in its window), the controller its sensor
timeout in wall-clock seconds since the last SYNC.

Defaults (``docs/can_protocol.md``, "Timing"):

* real time: ``REALTIME_TIMEOUT_S`` (at least ``MIN_PERIODS`` periods), both sides. The figure comes
  from measured scheduling stalls on a loaded 2-core host (``tests/hil/test_realtime_stress.py``:
  a session at 500 Hz over python-can-remote with two CPU-bound processes beside it, normal
  scheduling, while other jobs kept the load average at 5-9): the longest run of missed commands
  was 46-60 ms in most sessions and 100 ms in one, the longest gap between SYNCs at the controller
  44-56 ms and once 168 ms; 3 periods (6 ms) ended 5 of 5 such sessions (issue 14), 100 ms one
  of 5. A late command is held over (the rig applies the previous one) and counted, never fatal
  before the timeout.
* lock-step: ``LOCKSTEP_TIMEOUT_S`` (the rig waits for every command; its speed is not bounded).
* heartbeats: ``HEARTBEAT_TIMEOUT_S``, never shorter than the node's data timeout.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from hil.errors import ProtocolError

REALTIME_TIMEOUT_S = 0.2
"""Default command (rig) and sensor (controller) timeout in real time [s]."""
MIN_PERIODS = 3
"""The real-time default is never below this many periods."""
LOCKSTEP_TIMEOUT_S = 2.0
"""Default command and sensor timeout in lock-step [s]."""
HEARTBEAT_TIMEOUT_S = 0.5
"""Default heartbeat timeout [s] (5 heartbeat periods); at least the node's data timeout."""

_PATTERN = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(p|periods?|ms|s)?\s*$")


@dataclass(frozen=True)
class Timeout:
    """A timeout in sampling periods or in seconds (exactly one of the two is set).

    Attributes
    ----------
    periods : int or None
    seconds : float or None
    """

    periods: int | None = None
    seconds: float | None = None

    def in_periods(self, ts: float) -> int:
        """Whole periods of ``ts`` [s] covering the timeout (at least 1)."""
        if self.periods is not None:
            return self.periods
        return max(1, math.ceil(float(self.seconds) / ts - 1e-9))  # type: ignore[arg-type]

    def in_seconds(self, ts: float) -> float:
        """The timeout in seconds at period ``ts`` [s]."""
        if self.seconds is not None:
            return self.seconds
        return self.periods * ts  # type: ignore[operator]

    def __str__(self) -> str:
        if self.periods is not None:
            return f"{self.periods} periods"
        return f"{self.seconds * 1e3:.6g} ms"  # type: ignore[operator]


def parse_timeout(value: str | float | int | Timeout, what: str = "timeout") -> Timeout:
    """A `Timeout` from ``"3p"``, ``"3periods"``, ``"40ms"``, ``"0.04s"``, ``"0.04"`` or a number
    of seconds.

    Raises
    ------
    ProtocolError
        Not a positive finite timeout in one of these forms (the message names ``what``).
    """
    if isinstance(value, Timeout):
        return value
    if isinstance(value, bool):
        raise ProtocolError(f"{what} {value!r}: give e.g. 3p (periods), 40ms or 0.04 (seconds)")
    if isinstance(value, (int, float)):
        number, unit = float(value), "s"
    else:
        m = _PATTERN.match(str(value))
        if m is None:
            raise ProtocolError(f"{what} {value!r}: give e.g. 3p (periods), 40ms or 0.04 (seconds)")
        number, unit = float(m.group(1)), (m.group(2) or "s")
    if not math.isfinite(number) or number <= 0:
        raise ProtocolError(f"{what} {value!r}: it must be a positive, finite time or number of periods")
    if unit.startswith("p"):
        if number != int(number):
            raise ProtocolError(f"{what} {value!r}: a whole number of periods (e.g. 3p)")
        return Timeout(periods=int(number))
    return Timeout(seconds=number * (1e-3 if unit == "ms" else 1.0))


def default_data_timeout(mode: str, ts: float) -> Timeout:
    """The documented default command / sensor timeout for ``mode`` at period ``ts`` [s]."""
    if mode == "lockstep":
        return Timeout(seconds=LOCKSTEP_TIMEOUT_S)
    return Timeout(seconds=max(REALTIME_TIMEOUT_S, MIN_PERIODS * ts))


def heartbeat_timeout(given: str | float | Timeout | None, data_timeout_s: float, ts: float) -> float:
    """The heartbeat timeout [s]: ``given``, else ``HEARTBEAT_TIMEOUT_S``, and never below the
    node's data timeout."""
    base = HEARTBEAT_TIMEOUT_S if given is None else parse_timeout(given, "--heartbeat-timeout").in_seconds(ts)
    return max(base, data_timeout_s) if given is None else base
