"""hil.shm_channel: the spin-then-block wait, the doorbell, the timed re-check and dead peers.

Both endpoints live in this process on a socketpair; the writer is driven by hand so that each
path (doorbell, lost wake-up, stale doorbell, EOF, timeout) is taken on purpose.
"""

from __future__ import annotations

import socket
import threading
import time

import pytest

from hil import shm_channel
from hil.errors import LinkTimeout, PeerLost
from hil.shm_channel import SEQ, SLEEPING, Endpoint

pytestmark = pytest.mark.skipif(shm_channel.unavailable_reason() is not None,
                                reason=f"no shared-memory data path: {shm_channel.unavailable_reason()}")

A, B = 64, 128


@pytest.fixture
def pair():
    fd, mm = shm_channel.create_segment(4096)
    a, b = socket.socketpair()
    mm2 = shm_channel.attach_segment(fd, 4096)
    master = Endpoint(mm, a, tx_off=A, rx_off=B, spin=0.0, cpu_off=0, cpu_side=0)
    ctrl = Endpoint(mm2, b, tx_off=B, rx_off=A, spin=0.0, cpu_off=0, cpu_side=1)
    yield master, ctrl, a, b
    for ep in (master, ctrl):
        ep.release()
    for s in (a, b):
        s.close()
    mm.close()
    mm2.close()
    import os
    os.close(fd)


def _wait_until_sleeping(ep: Endpoint) -> None:
    deadline = time.monotonic() + 10
    while not ep.rx[SLEEPING]:
        assert time.monotonic() < deadline, "the waiter never went to sleep"
        time.sleep(0.001)


def _in_thread(fn, *args):
    box: dict = {}

    def run():
        try:
            box["value"] = fn(*args)
        except BaseException as exc:  # noqa: BLE001
            box["error"] = exc

    th = threading.Thread(target=run)
    th.start()
    return th, box


def test_doorbell_wakes_a_sleeping_waiter(pair) -> None:
    master, ctrl, _, _ = pair
    th, box = _in_thread(ctrl.wait_new, 10.0, "request")
    _wait_until_sleeping(ctrl)
    master.publish(7)
    th.join(10)
    assert box == {"value": 7}
    assert master.doorbells == 1 and ctrl.blocked == 1 and ctrl.woken == 1 and ctrl.late == 0
    assert ctrl.rx[SLEEPING] == 0


def test_lost_wakeup_is_recovered_by_the_timed_recheck(pair) -> None:
    """The race's outcome forced: the message published, the doorbell never sent."""
    master, ctrl, _, _ = pair
    th, box = _in_thread(ctrl.wait_new, 10.0, "request")
    _wait_until_sleeping(ctrl)
    t0 = time.monotonic()
    master.tx[SEQ] = 3      # publication without the doorbell check
    th.join(10)
    assert box == {"value": 3}
    assert ctrl.late == 1 and ctrl.woken == 0
    assert time.monotonic() - t0 < 2.0   # ~RECHECK_MAX_S at most, well under a second


def test_stale_doorbell_is_only_a_hint(pair) -> None:
    master, ctrl, a, _ = pair
    a.send(shm_channel.DOORBELL * 3)    # doorbells without a message
    th, box = _in_thread(ctrl.wait_new, 10.0, "request")
    _wait_until_sleeping(ctrl)
    assert th.is_alive()
    master.publish(1)
    th.join(10)
    assert box == {"value": 1}


def test_message_already_there_returns_at_once(pair) -> None:
    master, ctrl, _, _ = pair
    master.publish(1)
    assert ctrl.wait_new(0.0, "request") == 1
    ctrl.publish(1)
    master.wait_for(1, 0.0, "commands")
    assert master.blocked == ctrl.blocked == 0


@pytest.mark.parametrize("spin", [0.0, 5.0])
def test_timeout(pair, spin: float) -> None:
    master, _, _, _ = pair
    master.spin = spin
    t0 = time.monotonic()
    with pytest.raises(LinkTimeout, match="no commands from the peer within 0.3 s"):
        master.wait_for(1, 0.3, "commands")
    assert time.monotonic() - t0 < 3.0
    assert master.rx[SLEEPING] == 0


@pytest.mark.parametrize("spin", [0.0, 5.0])
def test_peer_closing_is_peer_lost(pair, spin: float) -> None:
    master, _, _, b = pair
    master.spin = spin
    threading.Timer(0.2, b.shutdown, (socket.SHUT_RDWR,)).start()
    t0 = time.monotonic()
    with pytest.raises(PeerLost, match="closed the lock-step link while waiting for commands"):
        master.wait_for(1, 8.0, "commands")
    elapsed = time.monotonic() - t0
    assert elapsed < 4.0, f"PeerLost after {elapsed:.2f} s"


def test_answer_published_just_before_the_peer_died_is_kept(pair) -> None:
    master, ctrl, _, b = pair
    ctrl.publish(1)
    b.shutdown(socket.SHUT_RDWR)
    master.wait_for(1, 1.0, "commands")   # the message is there: no PeerLost for this one
    with pytest.raises(PeerLost):
        master.wait_for(2, 1.0, "commands")


def test_sequence_wraps(pair) -> None:
    master, ctrl, _, _ = pair
    master.spin = ctrl.spin = 1.0
    s = 0
    for _ in range(600):
        s = (s + 1) & 0xFF
        master.publish(s)
        assert ctrl.wait_new(1.0, "request") == s
        ctrl.publish(s)
        master.wait_for(s, 1.0, "commands")


def test_sides_on_one_cpu_see_it(pair) -> None:
    """The CPU bytes: a spinning side yields only when the peer last waited on its CPU."""
    import os

    master, ctrl, _, _ = pair
    saved = os.sched_getaffinity(0)
    cpu = min(saved)
    os.sched_setaffinity(0, {cpu})
    try:
        assert not master.same_cpu()            # the controller has not published yet
        assert ctrl.same_cpu() and master.same_cpu()
        master._mv[master._cpu_peer] = 255 if cpu != 254 else 1   # the peer moved elsewhere
        assert not master.same_cpu()
    finally:
        os.sched_setaffinity(0, saved)


def test_spinning_on_the_peers_cpu_yields_to_it(pair) -> None:
    """Both sides in this process (one CPU's worth of GIL): the spinning waiter yields."""
    import os

    master, ctrl, _, _ = pair
    master.spin = 5.0
    saved = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(saved)})
    try:
        ctrl.same_cpu()
        th = threading.Timer(0.05, ctrl.publish, (1,))
        th.start()
        master.wait_for(1, 5.0, "commands")
        th.join()
    finally:
        os.sched_setaffinity(0, saved)
    assert master.yields > 0 and master.blocked == 0


def test_segment_is_sealed_and_anonymous() -> None:
    import fcntl
    import os

    fd, mm = shm_channel.create_segment(8192)
    try:
        with pytest.raises(OSError):
            os.ftruncate(fd, 4096)     # F_SEAL_SHRINK: a peer cannot SIGBUS the other
        assert os.readlink(f"/proc/self/fd/{fd}").startswith("/memfd:flexlink-lockstep")
        assert fcntl.fcntl(fd, fcntl.F_GET_SEALS) & fcntl.F_SEAL_SHRINK
        with pytest.raises(OSError, match="announced 4096"):
            shm_channel.attach_segment(fd, 4096)
    finally:
        mm.close()
        os.close(fd)
