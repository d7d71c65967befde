"""Wall-clock pacing of a real-time loop: sleep to the deadline, spin the last ~200 us; the
process's real-time policy (`set_realtime_priority`) and CPU affinity (`set_cpu_affinity`).

``time.sleep`` on this kind of host wakes 0.1 ms late at the median and up to ~1 ms at p99;
sleeping until ``spin`` before the deadline and busy-waiting the rest puts the median wake-up within
a microsecond of the deadline at the cost of ~10 % of one core at 1 kHz. (Never spin like this under
SCHED_FIFO: RT throttling would stall the whole process.)
"""

from __future__ import annotations

import contextlib
import gc
import time
from collections.abc import Iterator

import numpy as np


class DeadlineClock:
    """Periodic deadlines ``t0 + k * period`` on `time.perf_counter`.

    Parameters
    ----------
    period : float
        Period [s].
    spin : float
        Busy-wait this long before each deadline [s] (0: sleep only).
    """

    def __init__(self, period: float, spin: float = 200e-6) -> None:
        if period <= 0:
            raise ValueError(f"period = {period!r} s: it must be > 0")
        self.period = float(period)
        self.spin = float(spin)
        self.t0 = time.perf_counter()

    def start(self, t0: float | None = None) -> None:
        """Set deadline 0 to ``t0`` (default: now)."""
        self.t0 = time.perf_counter() if t0 is None else float(t0)

    def deadline(self, k: int) -> float:
        """Deadline of period ``k`` [perf_counter seconds]."""
        return self.t0 + k * self.period

    def wait_until(self, deadline: float) -> float:
        """Sleep, then spin, until ``deadline``; returns the lateness [s] (>= 0)."""
        remaining = deadline - time.perf_counter()
        if remaining > self.spin:
            time.sleep(remaining - self.spin)
        now = time.perf_counter()
        while now < deadline:
            now = time.perf_counter()
        return now - deadline


def latency_stats(samples_s: np.ndarray | list[float]) -> dict[str, float | int]:
    """``{n, p50_ms, p99_ms, max_ms}`` of latencies given in seconds (NaN entries ignored)."""
    x = np.asarray(samples_s, dtype=float)
    x = x[np.isfinite(x)]
    if not len(x):
        return {"n": 0, "p50_ms": float("nan"), "p99_ms": float("nan"), "max_ms": float("nan")}
    return {"n": int(len(x)), "p50_ms": float(np.percentile(x, 50) * 1e3),
            "p99_ms": float(np.percentile(x, 99) * 1e3), "max_ms": float(np.max(x) * 1e3)}


@contextlib.contextmanager
def gc_paused(enabled: bool = True) -> Iterator[None]:
    """Freeze the objects built so far and pause the cyclic garbage collector (its pauses are
    milliseconds on a loaded host); reference counting still frees everything acyclic."""
    if not enabled or not gc.isenabled():
        yield
        return
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()
        gc.unfreeze()


def set_realtime_priority(priority: int, pid: int = 0) -> None:
    """Run process ``pid`` (0: this one) under SCHED_RR at ``priority`` (1..99; 0: leave it alone).

    On a loaded host the scheduler can delay the wake-up of a sleeping real-time loop by several
    milliseconds; a real-time policy removes most of that. The loops here sleep most of each period
    and spin at most ~200 us, far from the kernel's RT throttling limit (95 % of a core by default).

    Raises
    ------
    hil.errors.LinkError
        The policy cannot be set (no permission: needs CAP_SYS_NICE or an rtprio limit).
    """
    if priority <= 0:
        return
    import os

    from hil.errors import LinkError

    if priority > 99:
        raise LinkError(f"--rt-priority {priority}: SCHED_RR priorities are 1..99")
    try:
        os.sched_setscheduler(pid, os.SCHED_RR, os.sched_param(int(priority)))
    except (PermissionError, OSError, AttributeError) as exc:
        raise LinkError(f"cannot set SCHED_RR priority {priority} on process {pid or os.getpid()}: {exc}; "
                        "run without --rt-priority or grant CAP_SYS_NICE / an rtprio limit") from exc


def parse_cpu_list(text: str) -> set[int]:
    """CPUs of a list in ``taskset -c`` form (``"1"``, ``"0,1"``, ``"0-3,6"``).

    Raises
    ------
    hil.errors.LinkError
        Not a CPU list.
    """
    from hil.errors import LinkError

    cpus: set[int] = set()
    items = [p.strip() for p in str(text).split(",")]
    try:
        if not text or not all(items):
            raise ValueError
        for item in items:
            lo, sep, hi = item.partition("-")
            a, b = int(lo), int(hi) if sep else int(lo)
            if a < 0 or b < a:
                raise ValueError
            cpus.update(range(a, b + 1))
    except ValueError:
        raise LinkError(f"--cpu {text!r}: give a CPU list such as 1, 0,1 or 0-1") from None
    return cpus


def set_cpu_affinity(cpus: str | set[int] | list[int] | None, pid: int = 0) -> set[int] | None:
    """Pin process ``pid`` (0: this one) to ``cpus`` (a `parse_cpu_list` string or a set; None:
    leave it alone); returns the CPUs set.

    Every CPU must be one this process may use (``os.sched_getaffinity``): an unknown or forbidden
    CPU is an error, never silently dropped.

    Raises
    ------
    hil.errors.LinkError
        A bad list, a CPU this host does not offer, or the kernel refused.
    """
    if cpus is None:
        return None
    import os

    from hil.errors import LinkError

    wanted = parse_cpu_list(cpus) if isinstance(cpus, str) else {int(c) for c in cpus}
    text = cpus if isinstance(cpus, str) else ",".join(map(str, sorted(wanted)))
    if not hasattr(os, "sched_setaffinity"):
        raise LinkError("--cpu: this platform has no CPU affinity (os.sched_setaffinity)")
    allowed = os.sched_getaffinity(0)
    missing = sorted(wanted - allowed)
    if missing:
        raise LinkError(f"--cpu {text}: CPU {', '.join(map(str, missing))} not available to this process "
                        f"(available: {_cpu_text(allowed)})")
    try:
        os.sched_setaffinity(pid, wanted)
    except OSError as exc:
        raise LinkError(f"cannot pin process {pid or os.getpid()} to CPU {text}: {exc}") from exc
    return wanted


def _cpu_text(cpus: set[int]) -> str:
    out: list[str] = []
    for c in sorted(cpus):
        if out and out[-1].split("-")[-1] == str(c - 1):
            out[-1] = f"{out[-1].split('-')[0]}-{c}"
        else:
            out.append(str(c))
    return ",".join(out)
