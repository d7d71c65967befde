"""Receiver side of E2E profile 2: the alive-counter check and the E2E state machine, per message.

AUTOSAR E2E profile 2 gives every frame a 4-bit alive counter; the CRC libraries only compute
checksums, so judging the counter sequence is the receiver's job. `CounterMonitor` implements the
profile's check (``E2E_P02Check``) for every message id a node receives, with its configuration
parameters

* ``MaxDeltaCounterInit`` = ``max_lost + 1`` (default 2): the largest counter step accepted, i.e.
  ``max_lost`` frames may be lost between two accepted ones;
* ``SyncCounterInit`` = ``sync_counter`` (default 2): after a counter outside that window, a new
  sequence is followed only after this many further frames continue it one by one;

and, on top, the profile-independent E2E state machine (``E2E_SMCheck``) reduced to its window:
more than ``max_errors`` rejected frames of one message among its last ``window`` frames (default
2 of 16) make that message INVALID (`CounterMonitor.invalid`): the node then stops with fault code
``E2E_ERROR`` (a second sender of the same id, a restarted peer, a gateway repeating frames).

Per frame (delta = (new - last valid) mod 16; status = the profile's ``E2E_P02STATUS_*``):

================  =============================================================  =========
status            condition                                                      frame
================  =============================================================  =========
``ok``            the first frame of the message (``INITIAL``), or delta = 1     accepted
``jump``          2 <= delta <= MaxDeltaCounterInit (``OKSOMELOST``)             accepted, lost frames counted
``sync``          else: continues the candidate sequence (its counter + 1),      rejected
                  fewer than SyncCounterInit frames so far (``SYNC``)
``ok``            else: continues the candidate after SyncCounterInit ``sync``   accepted: the candidate becomes the reference
                  frames
``repeated``      else: delta = 0 (``REPEATED``)                                 rejected
``sequence``      else: delta > MaxDeltaCounterInit (``WRONGSEQUENCE``)          rejected, starts a candidate sequence
================  =============================================================  =========

One deliberate difference from ``E2E_P02Check``: on ``WRONGSEQUENCE`` AUTOSAR moves its reference
(``LastValidCounter``) to the out-of-sequence counter at once, so two consecutive replayed old
frames put the receiver on the old sequence -- the second one is in ``SYNC`` and the next genuine
frame is ``WRONGSEQUENCE`` again. Here the reference stays where it was while the candidate is
being proven: a frame continuing the reference (delta 1 .. MaxDeltaCounterInit) is accepted and
drops the candidate. A sender that really restarted (only the new sequence is on the bus) costs
exactly what AUTOSAR costs, 1 + SyncCounterInit rejected frames; a few injected or replayed frames
cost nothing but their own rejection. (An alive counter is a fault detection, not a security
measure: whoever replays a whole run of frames can pass it, in AUTOSAR as here.)

``stale`` is time-based: no accepted frame of the message for longer than its timeout
(`CounterMonitor.stale`). `RejectCounts` tallies rejections by (message, reason) for reports and
the heartbeat.
"""

from __future__ import annotations

import logging
from collections import Counter as _Tally
from collections import deque
from dataclasses import dataclass, field

logger = logging.getLogger(__name__)

COUNTER_MODULO = 16

OK = "ok"
JUMP = "jump"
REPEATED = "repeated"
SEQUENCE = "sequence"
SYNC = "sync"
#: Statuses of rejected frames (the counter check).
REJECTED = frozenset({REPEATED, SEQUENCE, SYNC})
#: Rejections the E2E state machine counts (a ``sync`` frame is the consequence of a ``sequence``).
SM_ERRORS = frozenset({"length", "crc", "range", REPEATED, SEQUENCE})

DEFAULT_MAX_LOST = 1
DEFAULT_SYNC_COUNTER = 2
DEFAULT_WINDOW = 16
DEFAULT_MAX_ERRORS = 2


@dataclass
class _Track:
    last: int
    time: float
    candidate: int | None = None
    sync_left: int = 0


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
    """E2E profile 2 receiver state (alive counter, resynchronisation, state machine) per message.

    Parameters
    ----------
    max_lost : int
        Lost frames tolerated between two accepted ones (MaxDeltaCounterInit - 1); default 1.
        Must be below 14.
    counts : RejectCounts, optional
        Where rejections and lost frames are tallied (shared with the decoder); default: a new one.
    sync_counter : int
        SyncCounterInit: frames that must continue an out-of-window sequence, after its first
        frame, before it is followed (default 2; 0 follows it from its second frame).
    window, max_errors : int
        E2E state machine: a message is INVALID when more than ``max_errors`` of its last
        ``window`` frames were rejected (default 2 of 16); see `invalid`.
    """

    def __init__(self, max_lost: int = DEFAULT_MAX_LOST, counts: RejectCounts | None = None,
                 sync_counter: int = DEFAULT_SYNC_COUNTER, window: int = DEFAULT_WINDOW,
                 max_errors: int = DEFAULT_MAX_ERRORS) -> None:
        if not 0 <= max_lost < COUNTER_MODULO - 2:
            raise ValueError(f"max_lost = {max_lost}: it must be in [0, {COUNTER_MODULO - 3}]")
        if not 0 <= sync_counter < COUNTER_MODULO:
            raise ValueError(f"sync_counter = {sync_counter}: it must be in [0, {COUNTER_MODULO - 1}]")
        if window < 1 or not 0 <= max_errors < window:
            raise ValueError(f"window = {window}, max_errors = {max_errors}: need 0 <= max_errors < window")
        self.max_lost = int(max_lost)
        self.max_delta = self.max_lost + 1
        self.sync_counter = int(sync_counter)
        self.window = int(window)
        self.max_errors = int(max_errors)
        self.counts = counts if counts is not None else RejectCounts()
        self._tracks: dict[str, _Track] = {}
        self._errors: dict[str, deque] = {}
        self.invalid: str | None = None
        """Name of the first message whose E2E state machine went INVALID (None: none)."""
        self.invalid_reason = ""

    def reset(self) -> None:
        """Forget every message (the next frame of each is accepted as a first frame)."""
        self._tracks.clear()
        self._errors.clear()
        self.invalid = None
        self.invalid_reason = ""

    def record(self, frame: str, error: str | None) -> None:
        """Feed the E2E state machine of ``frame`` one received frame (``error``: the rejection
        reason, None when accepted). Called by `check` and, for length, CRC and range
        rejections, by the decoder."""
        hist = self._errors.get(frame)
        if hist is None:
            hist = self._errors[frame] = deque(maxlen=self.window)
        hist.append(error if error in SM_ERRORS else None)
        if error in SM_ERRORS and self.invalid is None:
            bad = [e for e in hist if e is not None]
            if len(bad) > self.max_errors:
                self.invalid = frame
                kinds = ", ".join(f"{k} {bad.count(k)}" for k in sorted(set(bad)))
                self.invalid_reason = (
                    f"{frame}: {len(bad)} of its last {len(hist)} frames rejected ({kinds}; the E2E state machine "
                    f"allows {self.max_errors}): a second sender of {frame} on the bus, a restarted peer or a "
                    "faulty gateway; one sender per message id"
                )
                logger.error("E2E state machine INVALID: %s", self.invalid_reason)

    def check(self, frame: str, counter: int, now: float) -> str:
        """Classify ``counter`` of message ``frame`` received at ``now`` [s] and update the track.

        Returns
        -------
        str
            ``"ok"``, ``"jump"`` (accept: the frame is valid) or ``"repeated"``, ``"sequence"``,
            ``"sync"`` (reject: counted in `counts` under that reason).
        """
        track = self._tracks.get(frame)
        if track is None:
            self._tracks[frame] = _Track(counter, now)
            self.record(frame, None)
            return OK
        delta = (counter - track.last) % COUNTER_MODULO
        if delta == 1:
            track.last, track.time, track.candidate = counter, now, None
            self.record(frame, None)
            return OK
        if 2 <= delta <= self.max_delta:
            self.counts.lost[frame] += delta - 1
            track.last, track.time, track.candidate = counter, now, None
            self.record(frame, None)
            return JUMP
        # outside the reference window: a frame continuing the candidate sequence is judged as such
        # first (a restarted sender's counter may pass the old reference: that is not a repetition)
        if track.candidate is not None and (counter - track.candidate) % COUNTER_MODULO == 1:
            track.candidate = counter
            if track.sync_left > 0:
                track.sync_left -= 1
                return self._reject(frame, SYNC)
            logger.warning("%s: alive counter re-synchronised at %d (was %d) after %d consecutive frames of the "
                           "new sequence", frame, counter, track.last, self.sync_counter + 2)
            track.last, track.time, track.candidate = counter, now, None
            self.record(frame, None)
            return OK
        if delta == 0:
            return self._reject(frame, REPEATED)
        track.candidate, track.sync_left = counter, self.sync_counter
        return self._reject(frame, SEQUENCE)

    def _reject(self, frame: str, reason: str) -> str:
        self.counts.reject(frame, reason)
        self.record(frame, reason)
        return reason

    def last_time(self, frame: str) -> float | None:
        """Arrival time of the last accepted frame of ``frame`` (None: none yet)."""
        track = self._tracks.get(frame)
        return None if track is None else track.time

    def stale(self, frame: str, now: float, timeout: float) -> bool:
        """True when no frame of ``frame`` was accepted within ``timeout`` [s] before ``now``
        (a message never received is stale)."""
        track = self._tracks.get(frame)
        return track is None or now - track.time > timeout
