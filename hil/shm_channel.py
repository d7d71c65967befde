"""Shared-memory lock-step channel: per-message data in an anonymous memfd segment, a Unix socket
as doorbell and liveness channel, a bounded spin-then-block wait.

One segment holds one *block* per direction. A block is written by one side (the writer) and waited
on by the other (the waiter)::

    byte 0   seq       u8, written by the writer after the payload (the publication)
    byte 1   sleeping  u8, written by the waiter: 1 while it is blocked on the socket
    byte 2-  payload   defined by the user of the channel (`hil.lockstep`); on the same 64-byte
                       line as ``seq`` as far as it fits, so one cache-line transfer brings both

Publishing a message (`Endpoint.publish`): write the payload, store the new ``seq``, then load the
waiter's ``sleeping`` byte and, when it is set, send one doorbell byte on the socket.

Waiting (`Endpoint.wait_for` / `Endpoint.wait_new`) has three phases, all bounded:

1. pure spin, `PURE_SPIN_S` (20 us, longer than a control law's step): loads of ``seq``, the
   clock read every 16 loads;
2. the rest of the ``spin`` budget (`hil.lockstep.SPIN_BEFORE_BLOCK_S`, 200 us): the same loads,
   a zero-timeout ``poll`` of the socket every `PEER_POLL_S` (a dead peer is noticed while
   spinning) and, every `CPU_CHECK_S`, a look at the CPU the peer last waited on: while it is this
   side's CPU, the peer cannot answer before this side gives the CPU up, so the loop calls
   ``sched_yield`` instead of spinning. On a loaded host the scheduler often puts both processes
   on one CPU (the doorbell's wake-up pulls the peer over), and spinning there costs the whole
   budget per wait: 400-850 us per step instead of ~15 us measured by ``bench/link.py``. Each side
   publishes its CPU (``sched_getcpu``) in a shared byte when it starts to wait, off the
   critical path; a side never yields to a process that is not its peer;
3. block: store ``sleeping = 1``, load ``seq`` again and ``poll`` the socket: a doorbell byte,
   EOF / ECONNRESET (the peer died: `hil.errors.PeerLost`) or the timeout
   (`hil.errors.LinkTimeout`) ends it.

The lost wake-up race, and why a bounded re-check handles it: "store sleeping, load seq" on the
waiter and "store seq, load sleeping" on the writer is Dekker's pattern, and x86-64 (TSO) lets a
load pass an earlier store to another address (the store waits in the store buffer). Both loads can
then see the old values: the waiter blocks although the message is there, and the writer sends no
doorbell. Only a full fence (``mfence`` or a locked instruction) between each store and load
prevents it, and pure Python has no way to issue one. So the blocked waiter never sleeps without a
deadline: it wakes after `RECHECK_S` (1 ms) and loads ``seq`` again, then after 2, 4, ... ms up to
`RECHECK_MAX_S`. The race window is the few store-buffer cycles around the moment the waiter goes
to sleep; once its ``sleeping`` store is visible, every later publication sees it. The first
re-check therefore always catches a lost wake-up: it costs at most `RECHECK_S`, never correctness,
and an idle waiter wakes only ~16 times per second. (`Endpoint.late` counts the re-checks that
found the message without a doorbell: lost wake-ups and doorbells slower than 1 ms, which a loaded
host produces; ``bench/link.py`` sees a few per 10^4 blocked waits.) A doorbell is only a hint: the waiter drains the
socket and re-checks ``seq``, so a stale doorbell (sent while the waiter was waking up anyway) only
costs one extra loop.

Ordering of the data itself needs no fence on x86-64: stores are seen by other cores in program
order (payload before ``seq``) and loads are not reordered with loads (``seq`` before payload), and
every access is a separate C call of the interpreter, which the compiler cannot reorder. Other
architectures (ARM, POWER) give no such guarantee, so `unavailable_reason` refuses them and
`hil.lockstep` falls back to its socket data path (and logs why).

The segment is an anonymous ``memfd_create`` file (sealed against resizing) whose descriptor the
creating side passes over the Unix socket (``SCM_RIGHTS``): it has no name, nothing appears in
/dev/shm, and the kernel frees it when the last process that maps it exits, SIGKILL included.
"""

from __future__ import annotations

import mmap
import os
import platform
import select
import socket
import sys
import time

from hil.errors import LinkTimeout, PeerLost, ProtocolError

#: Cache-line size the blocks are aligned to [bytes].
LINE = 64
SEQ, SLEEPING, PAYLOAD = 0, 1, 2
#: First re-check of ``seq`` after a waiter blocks [s]: the most a lost wake-up can cost.
RECHECK_S = 1e-3
#: Longest sleep between re-checks of a blocked waiter [s] (the re-check interval doubles up to it).
RECHECK_MAX_S = 64e-3
#: While spinning, the socket is polled (zero timeout) this often for EOF / ECONNRESET [s].
PEER_POLL_S = 1e-3
#: The first part of a spin: loads of ``seq`` and the clock only [s] (covers a control law's step).
PURE_SPIN_S = 20e-6
#: After it, a spinning side compares its CPU with the peer's this often [s], and yields the CPU
#: while they are the same (the peer cannot answer while we spin on its CPU).
CPU_CHECK_S = 20e-6
#: Set to ``0`` in a controller's environment to refuse shared memory (socket data path).
ENV_DISABLE = "FLEXLINK_LOCKSTEP_SHM"
DOORBELL = b"\x01"
_TSO_MACHINES = {"x86_64", "amd64", "i386", "i686", "x86"}
_R16 = (None,) * 16


def _load_getcpu():
    """``sched_getcpu()`` of the C library (-1 where it is missing)."""
    try:
        import ctypes

        fn = ctypes.CDLL(None, use_errno=True).sched_getcpu
        fn.restype, fn.argtypes = ctypes.c_int, []
        fn()
        return fn
    except (OSError, AttributeError):
        return lambda: -1


_getcpu = _load_getcpu()


def unavailable_reason() -> str | None:
    """Why this host cannot run the shared-memory data path (None: it can)."""
    if os.environ.get(ENV_DISABLE, "1").strip() == "0":
        return f"{ENV_DISABLE}=0 in the controller's environment"
    if not sys.platform.startswith("linux") or not hasattr(os, "memfd_create"):
        return f"os.memfd_create is not available on {sys.platform}"
    if not hasattr(socket, "send_fds"):
        return "socket.send_fds (SCM_RIGHTS) is not available"
    machine = platform.machine().lower()
    if machine not in _TSO_MACHINES:
        return (f"{machine or 'this CPU'} does not keep stores in program order (only x86 does) and "
                "Python has no memory barrier to make it")
    return None


def round_up(n: int, to: int = LINE) -> int:
    return -(-n // to) * to


def create_segment(size: int, name: str = "flexlink-lockstep") -> tuple[int, mmap.mmap]:
    """A zeroed anonymous memfd segment of ``size`` bytes (sealed against resizing) and its mapping.

    The caller owns the descriptor (close it once it has been passed on).
    """
    fd = os.memfd_create(name, os.MFD_CLOEXEC | getattr(os, "MFD_ALLOW_SEALING", 0))
    try:
        os.ftruncate(fd, size)
        try:  # the peer can then neither shrink it under us (SIGBUS) nor grow it
            import fcntl

            fcntl.fcntl(fd, fcntl.F_ADD_SEALS, fcntl.F_SEAL_SHRINK | fcntl.F_SEAL_GROW | fcntl.F_SEAL_SEAL)
        except (ImportError, AttributeError, OSError):
            pass
        return fd, mmap.mmap(fd, size)
    except BaseException:
        os.close(fd)
        raise


def attach_segment(fd: int, size: int) -> mmap.mmap:
    """Map the segment of descriptor ``fd`` (received from the peer), checking its size."""
    actual = os.fstat(fd).st_size
    if actual != size:
        raise OSError(f"shared segment has {actual} bytes, the peer announced {size}")
    return mmap.mmap(fd, size)


def send_fd(sock: socket.socket, fd: int) -> None:
    """Pass ``fd`` to the peer (one byte ``F`` carries it)."""
    socket.send_fds(sock, [b"F"], [fd])


def send_no_fd(sock: socket.socket) -> None:
    """Tell the peer waiting in `recv_fd` that no descriptor comes (one byte ``N``)."""
    sock.sendall(b"N")


def recv_fd(sock: socket.socket, timeout: float) -> int | None:
    """Receive the descriptor sent by `send_fd` within ``timeout`` seconds (None: `send_no_fd`)."""
    r, _, _ = select.select([sock], [], [], timeout)
    if not r:
        raise LinkTimeout(f"no shared-memory descriptor from the peer within {timeout} s")
    try:
        data, fds, _, _ = socket.recv_fds(sock, 1, 1)
    except (ConnectionResetError, BrokenPipeError) as exc:
        raise PeerLost(f"the peer closed the lock-step link while passing the shared memory: {exc}") from None
    if not data:
        raise PeerLost("the peer closed the lock-step link while passing the shared memory")
    if data == b"F" and len(fds) == 1:
        return fds[0]
    for fd in fds:
        os.close(fd)
    if data == b"N":
        return None
    raise ProtocolError(f"expected one descriptor with b'F', got {data!r} and {len(fds)} descriptors")


class Endpoint:
    """One side of the channel: publishes into ``tx``, waits on ``rx``.

    Parameters
    ----------
    mm : mmap.mmap
        The shared segment.
    sock : socket.socket
        Connected Unix socket to the peer (blocking; carries doorbell bytes and EOF only).
    tx_off, rx_off : int
        Offsets of the block this side writes and of the block it waits on.
    spin : float
        Seconds a wait loads ``seq`` before it blocks (0: block at once; always bounded).
    cpu_off, cpu_side : int, optional
        Offset of two bytes (on a line of their own) where the sides publish the CPU they wait on,
        and this side's byte (0 or 1). Without them a spinning side never yields its CPU.

    Attributes
    ----------
    blocked, doorbells, woken, late, yields : int
        Waits that blocked, doorbells sent, blocked waits ended by a doorbell, blocked waits that
        found the message on a timed re-check without a doorbell (lost or slow wake-ups), CPU
        yields to a peer that waits for the same CPU.
    """

    def __init__(self, mm: mmap.mmap, sock: socket.socket, tx_off: int, rx_off: int, spin: float,
                 cpu_off: int | None = None, cpu_side: int = 0) -> None:
        self._mv = memoryview(mm)
        self.tx = self._mv[tx_off:tx_off + LINE]
        self.rx = self._mv[rx_off:rx_off + LINE]
        self.sock = sock
        self.spin = max(0.0, float(spin))
        self.seen = 0  # a fresh segment is zeroed; the peer may publish before this side attaches
        self._poller = select.poll()
        self._poller.register(sock, select.POLLIN)
        self._drain_buf = bytearray(64)
        self.blocked = self.doorbells = self.woken = self.late = self.yields = 0
        self._cpu_mine = None if cpu_off is None else cpu_off + cpu_side
        self._cpu_peer = None if cpu_off is None else cpu_off + 1 - cpu_side

    # -- writer --------------------------------------------------------------------------------
    def publish(self, seq: int) -> None:
        """Publish the payload already written to ``tx`` as message ``seq`` (0-255)."""
        tx = self.tx
        tx[SEQ] = seq
        if tx[SLEEPING]:
            self.ring()

    def ring(self) -> None:
        """Send one doorbell byte (errors ignored: the peer's next wait reports a dead peer, and a
        full socket already holds doorbells)."""
        try:
            self.sock.send(DOORBELL, socket.MSG_DONTWAIT)
            self.doorbells += 1
        except OSError:
            pass

    # -- waiter --------------------------------------------------------------------------------
    def wait_for(self, want: int, timeout: float | None, what: str) -> None:
        """Wait until ``rx`` carries message ``want`` (or raise LinkTimeout / PeerLost)."""
        rx = self.rx
        if rx[0] == want:  # rx[SEQ]; literals in the loops (this is the latency)
            return
        now = t0 = time.perf_counter()
        if self.spin > 0.0 and not self.same_cpu():  # pure spin: loads and the clock only
            end = t0 + (self.spin if self.spin < PURE_SPIN_S else PURE_SPIN_S)
            while now < end:
                for _ in _R16:
                    if rx[0] == want:
                        return
                now = time.perf_counter()
        self._slow(lambda: rx[SEQ] == want, t0, timeout, what)

    def wait_new(self, timeout: float | None, what: str) -> int:
        """Wait until ``rx`` carries a message other than the last one seen; returns its seq."""
        rx = self.rx
        seen = self.seen
        v = rx[0]
        if v == seen:
            now = t0 = time.perf_counter()
            if self.spin > 0.0 and not self.same_cpu():  # pure spin: loads and the clock only
                end = t0 + (self.spin if self.spin < PURE_SPIN_S else PURE_SPIN_S)
                while now < end:
                    for _ in _R16:
                        v = rx[0]
                        if v != seen:
                            self.seen = v
                            return v
                    now = time.perf_counter()
            self._slow(lambda: rx[SEQ] != seen, t0, timeout, what)
            v = rx[SEQ]
        self.seen = v
        return v

    def wait_new_rest(self, t0: float, timeout: float | None, what: str) -> int:
        """`wait_new` after its pure spin (done by the caller since ``t0``): returns the new seq."""
        rx = self.rx
        seen = self.seen
        self._slow(lambda: rx[SEQ] != seen, t0, timeout, what)
        v = self.seen = rx[SEQ]
        return v

    def _slow(self, arrived, t0: float, timeout: float | None, what: str) -> None:
        """The rest of the spin budget (polling the socket for a dead peer, yielding the CPU while
        the peer is on this one), then `_block`."""
        spin = self.spin
        if timeout is not None and timeout < spin:
            spin = timeout
        end = t0 + spin
        now = time.perf_counter()
        poll_at = t0 + PEER_POLL_S
        cpu_at = now
        while now < end:
            if now >= cpu_at:
                shared = self.same_cpu()
                cpu_at = now + CPU_CHECK_S
            if shared:
                self.yields += 1
                os.sched_yield()  # the peer waits for this CPU: let it answer
                if arrived():
                    return
            else:
                for _ in _R16:
                    if arrived():
                        return
            now = time.perf_counter()
            if now >= poll_at:
                poll_at = now + PEER_POLL_S
                if self._poller.poll(0):
                    self._drain(arrived, what)
        self._block(arrived, t0, timeout, what)

    def same_cpu(self) -> bool:
        """Publish the CPU this side runs on (as number + 1; 0: unknown) and compare it with the
        peer's, published the same way when it last started to wait."""
        if self._cpu_mine is None:
            return False
        cpu = _getcpu()
        if cpu < 0:
            return False
        mine = cpu + 1 if cpu < 254 else 255
        self._mv[self._cpu_mine] = mine
        return self._mv[self._cpu_peer] == mine and mine != 255

    def _block(self, arrived, t0: float, timeout: float | None, what: str) -> None:
        """Sleep on the socket until ``arrived()``; timed re-checks bound a lost wake-up."""
        rx = self.rx
        self.blocked += 1
        deadline = None if timeout is None else t0 + timeout
        recheck = RECHECK_S
        rx[SLEEPING] = 1
        try:
            while not arrived():
                wait = recheck
                if deadline is not None:
                    remaining = deadline - time.perf_counter()
                    if remaining <= 0.0:
                        raise LinkTimeout(f"no {what} from the peer within {timeout} s")
                    wait = min(wait, remaining)
                if self._poller.poll(wait * 1e3):
                    self._drain(arrived, what)
                    if arrived():
                        self.woken += 1
                        return
                elif arrived():
                    self.late += 1
                    return
                recheck = min(2.0 * recheck, RECHECK_MAX_S)
        finally:
            rx[SLEEPING] = 0

    def _drain(self, arrived, what: str) -> None:
        """Read pending doorbell bytes; EOF / ECONNRESET -> PeerLost unless the message is there."""
        try:
            k = self.sock.recv_into(self._drain_buf, len(self._drain_buf), socket.MSG_DONTWAIT)
        except BlockingIOError:
            return
        except (ConnectionResetError, BrokenPipeError) as exc:
            if arrived():
                return
            raise PeerLost(f"the peer closed the lock-step link while waiting for {what}: {exc}") from None
        if k == 0 and not arrived():
            raise PeerLost(f"the peer closed the lock-step link while waiting for {what}")

    @property
    def stats(self) -> dict[str, int]:
        return {"blocked": self.blocked, "doorbells": self.doorbells, "woken": self.woken, "late": self.late,
                "yields": self.yields}

    def release(self) -> None:
        """Drop this endpoint's views of the segment (before the mapping is closed)."""
        self.tx.release()
        self.rx.release()
        self._mv.release()
