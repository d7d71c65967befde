"""Receiver-side alive-counter tracking of E2E-protected frames (our own, per message).

AUTOSAR E2E profile 2 gives every cyclic frame a 4-bit alive counter; the CRC libraries only
compute checksums, so judging the counter sequence is the receiver's job. `CounterMonitor` keeps,
per message, the last accepted counter and the time it arrived, and classifies each new counter:

=============  ====================================================  ===========
status         condition (delta = (new - last) mod 16)               frame
=============  ====================================================  ===========
``ok``         delta = 1 (or the first frame of the message)          accepted
``jump``       2 <= delta <= 1 + max_lost (frames were lost)          accepted, lost frames counted
``repeated``   delta = 0                                             rejected
``sequence``   delta > 1 + max_lost (out of order, old or replayed)   rejected
=============  ====================================================  ===========

After a ``sequence`` rejection the monitor re-synchronises only when the next frame continues the
rejected one (its counter + 1): a single injected old frame cannot shift the reference, a sender
that really restarted is followed after one lost frame. ``stale`` is time-based: no accepted frame
of the message for longer than its timeout (`CounterMonitor.stale`).

`RejectCounts` tallies rejections by (message, reason) for reports and the heartbeat.
"""

from __future__ import annotations

import logging
from collections import Counter as _Tally
from dataclasses import dataclass, field

logger = logging.getLogger(__name__)

COUNTER_MODULO = 16

OK = "ok"
JUMP = "jump"
REPEATED = "repeated"
SEQUENCE = "sequence"


@dataclass
class _Track:
    last: int
    time: float
    candidate: int | None = None


@dataclass
class RejectCounts:
    """Rejected frames by ``(message, reason)`` plus lost frames (counter jumps) by message."""

    rejected: _Tally = field(default_factory=_Tally)
    lost: _Tally = field(default_factory=_Tally)

    def reject(self, frame: str, reason: str) -> None:
        """Count one rejected frame."""
        self.rejected[(frame, reason)] += 1

    @property
    def total(self) -> int:
        """Number of rejected frames."""
        return int(sum(self.rejected.values()))

    def by_reason(self) -> dict[str, int]:
        """Rejections summed over messages, ``{reason: n}``."""
        out: dict[str, int] = {}
        for (_, reason), n in self.rejected.items():
            out[reason] = out.get(reason, 0) + n
        return out

    def as_dict(self) -> dict[str, object]:
        """JSON-friendly summary."""
        return {
            "rejected_total": self.total,
            "rejected": {f"{f}:{r}": n for (f, r), n in sorted(self.rejected.items())},
            "lost": dict(sorted(self.lost.items())),
        }


class CounterMonitor:
    """Alive-counter and freshness tracking for the messages one node receives.

    Parameters
    ----------
    max_lost : int
        Lost frames tolerated between two accepted ones (profile 2's MaxDeltaCounter - 1);
        default 1. Must be below 14.
    counts : RejectCounts, optional
        Where rejections and lost frames are tallied (shared with the decoder); default: a new one.
    """

    def __init__(self, max_lost: int = 1, counts: RejectCounts | None = None) -> None:
        if not 0 <= max_lost < COUNTER_MODULO - 2:
            raise ValueError(f"max_lost = {max_lost}: it must be in [0, {COUNTER_MODULO - 3}]")
        self.max_lost = int(max_lost)
        self.counts = counts if counts is not None else RejectCounts()
        self._tracks: dict[str, _Track] = {}

    def reset(self) -> None:
        """Forget every message (the next frame of each is accepted as a first frame)."""
        self._tracks.clear()

    def check(self, frame: str, counter: int, now: float) -> str:
        """Classify ``counter`` of message ``frame`` received at ``now`` [s] and update the track.

        Returns
        -------
        str
            ``"ok"``, ``"jump"`` (accept: the frame is valid) or ``"repeated"``, ``"sequence"``
            (reject: counted in `counts` under that reason).
        """
        track = self._tracks.get(frame)
        if track is None:
            self._tracks[frame] = _Track(counter, now)
            return OK
        delta = (counter - track.last) % COUNTER_MODULO
        if delta == 1:
            track.last, track.time, track.candidate = counter, now, None
            return OK
        if delta == 0:
            self.counts.reject(frame, REPEATED)
            return REPEATED
        if delta <= 1 + self.max_lost:
            self.counts.lost[frame] += delta - 1
            track.last, track.time, track.candidate = counter, now, None
            return JUMP
        if track.candidate is not None and (counter - track.candidate) % COUNTER_MODULO == 1:
            logger.warning("%s: alive counter re-synchronised at %d (was %d)", frame, counter, track.last)
            track.last, track.time, track.candidate = counter, now, None
            return JUMP
        track.candidate = counter
        self.counts.reject(frame, SEQUENCE)
        return SEQUENCE

    def last_time(self, frame: str) -> float | None:
        """Arrival time of the last accepted frame of ``frame`` (None: none yet)."""
        track = self._tracks.get(frame)
        return None if track is None else track.time

    def stale(self, frame: str, now: float, timeout: float) -> bool:
        """True when no frame of ``frame`` was accepted within ``timeout`` [s] before ``now``
        (a message never received is stale)."""
        track = self._tracks.get(frame)
        return track is None or now - track.time > timeout
