"""Lock-step link: the controller in its own OS process, one request/response per step, the data in
shared memory and a Unix domain socket as control channel.

The Unix socket carries the handshake, liveness (EOF / ECONNRESET when a peer dies) and the
doorbell that wakes a blocked peer; the per-step data (op, t, measured values, status, commands)
lives in an anonymous ``memfd`` segment the controller creates and passes to the master over the
socket (``SCM_RIGHTS``, see `hil.shm_channel`). Each side publishes a message by writing its
payload and then a sequence number; the other side spins on that number for at most
`SPIN_BEFORE_BLOCK_S`, then marks itself asleep and blocks on the socket, and the writer sends a
one-byte doorbell when its peer sleeps. The lost wake-up race between "I sleep" and "new sequence"
is handled by a 1 ms timed re-check (`hil.shm_channel` says why a fence is not an option). A side
that spins while its peer waits for the same CPU yields it instead (the scheduler often puts both
processes on one CPU when the host is loaded).

Wire format of the socket (all little-endian; doubles are IEEE 754 binary64 on every supported
host, so values cross the link bit for bit, in shared memory as on the socket):

* handshake -- the master sends ``b"FLXL" + u16 version`` and, from version 2, ``u16 flags``
  (bit 0: shared memory wanted) ``+ f64 spin`` (the spin budget both sides use [s]); the
  controller answers with ``u32 length`` + a UTF-8 JSON object ``{"measured": [...],
  "commands": [...], "sample_time": Ts, "law": name, "pid": pid, "transport": "shm" | "socket",
  "shm": {"size": bytes} | "shm_unavailable": reason}``. With ``"shm"`` it then sends one byte
  ``F`` carrying the segment's descriptor, and the master answers ``S`` (mapped: shared-memory data
  path) or ``K`` (it could not: socket data path, logged);
* shared-memory data path -- the segment (`_ShmLayout`): a header line (layout, and the CPU each
  side last waited on), the request block ``u8 seq, u8 sleeping, u8 op @2, f64 t @8, f64
  measured[n] @16`` and the response block ``u8 seq, u8 sleeping, u8 status @2, u32 message
  length @4, f64 commands[m] @8``, each from a 64-byte line boundary, then the law's error message;
  the socket carries doorbell bytes (and EOF) only;
* socket data path (version 1 masters, a host without memfd, non-x86 CPUs) -- request ``u8 op,
  f64 t, f64 measured[n]`` (op 1 = step, 2 = reset, 3 = close), response ``u8 status, f64
  commands[m]`` (status 0 = ok; 1 = the law raised: ``u32 length`` + UTF-8 message follow). Reset
  and close answer with ``status, zeros``.

Why this design (measured by ``bench/link.py`` on this 2-core host, one step's message between two
Python processes, round trip p50): Unix socket with a blocking reader 12-36 us (the kernel wake-up
dominates); the same socket polled with non-blocking reads ~5-6 us; shared memory with a spinning
waiter ~0.5-0.7 us; shared memory with a blocking semaphore pair 2-50 us; this link's channel
(`hil.shm_channel`) 0.8-1.1 us. Shared memory with a bounded spin keeps the spinning figure, and
the socket beside it keeps what made the socket the first choice:

* a socket reports the controller's death at once (EOF / ECONNRESET on the next read; a spinning
  side polls it every `hil.shm_channel.PEER_POLL_S`); a semaphore wait only ends at its timeout,
  and an anonymous memfd leaves nothing in /dev/shm after a SIGKILL;
* unbounded spinning burns a core per waiting side (the host has two, shared) and is forbidden under
  SCHED_FIFO (RT throttling stalls the process); the bounded spin falls back to blocking on the
  socket and its doorbell;
* a socket lets the master connect to a controller started separately (another terminal, another
  user), the same way the CAN link does.

The link adds ~0.8-1.5 us per step on shared memory when each process has a CPU (the socket data
path ~6-7 us); the ratios to the in-process law, and what a loaded host does to them, are in
docs/can_protocol.md ("Lock-step link"), printed by ``python bench/link.py --skip-realtime``.
"""

from __future__ import annotations

import json
import logging
import os
import select
import socket
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from hil import shm_channel
from hil.node import remove_stale_sockets
from hil.errors import LinkError, LinkTimeout, PeerLost, ProtocolError
from hil.shm_channel import LINE, Endpoint, round_up

logger = logging.getLogger(__name__)

MAGIC = b"FLXL"
VERSION = 2
OP_STEP, OP_RESET, OP_CLOSE = 1, 2, 3
STATUS_OK, STATUS_FAILED = 0, 1
FLAG_SHM = 1
TRANSPORTS = ("auto", "shm", "socket")
_HELLO = struct.Struct("<4sH")
_HELLO2 = struct.Struct("<Hd")  # version >= 2: flags, spin budget [s]
_LEN = struct.Struct("<I")
REPO_ROOT = Path(__file__).resolve().parents[1]


class ControllerFailed(LinkError, RuntimeError):
    """The control law raised inside the controller process (its message is passed on)."""


#: How long a waiting side spins (shared memory) or polls the socket (socket data path) before it
#: blocks in the kernel [s]. Waking a blocked process costs ~20-60 us on an idle 2-core host (more
#: than the 2-DOF step itself); spinning answers in ~1 us. The budget bounds the CPU a waiting side
#: burns per step; `LockstepPort` sends its ``spin`` to the controller, which uses the same.
SPIN_BEFORE_BLOCK_S = 200e-6
#: Largest spin budget a controller accepts from a master [s] (tests and benchmarks ask for long
#: spins to keep every wait off the doorbell path; spinning is never unbounded).
SPIN_MAX_S = 10.0
_R16 = (None,) * 16


class _NumpyCopy:
    """``writer[:] = doubles`` into an ``out`` array a memoryview cannot take (numpy converts)."""

    def __init__(self, out: np.ndarray) -> None:
        self.out = out

    def __setitem__(self, key: object, value: Any) -> None:
        self.out[:] = np.frombuffer(value, dtype="<f8")  # a view for this copy only


class _ShmLayout:
    """Offsets of the shared segment for ``n`` measured values and ``m`` commands.

    Each block starts on a 64-byte line with ``seq`` (byte 0) and ``sleeping`` (byte 1), the
    payload right after them: up to 6 measured values (7 commands) share the line with ``seq``, so
    the waiter gets the whole message in one cache-line transfer.
    """

    HEADER = struct.Struct("<4sHHHIIII")  # b"FLXS", layout version, n, m, request, response, message, size
    CPUS = 48                             # in the header line: the CPU each side waits on (master, controller)
    MAGIC, LAYOUT = b"FLXS", 2
    OP, T, MEAS = 2, 8, 16          # request block: after seq (0) and sleeping (1)
    STATUS, MSG_LEN, CMD = 2, 4, 8  # response block
    MSG_LEN_S = struct.Struct("<I")

    def __init__(self, n: int, m: int) -> None:
        self.n, self.m = n, m
        self.req = LINE
        self.rsp = self.req + round_up(self.MEAS + 8 * n)
        self.msg = self.rsp + round_up(self.CMD + 8 * m)
        self.size = round_up(self.msg + 4096, 4096)
        self.msg_cap = self.size - self.msg

    def _header(self) -> bytes:
        return self.HEADER.pack(self.MAGIC, self.LAYOUT, self.n, self.m, self.req, self.rsp, self.msg, self.size)

    def write_header(self, mm: Any) -> None:
        mm[:self.HEADER.size] = self._header()

    def check_header(self, mm: Any) -> None:
        got = bytes(mm[:self.HEADER.size])
        if got != self._header():
            raise ProtocolError(f"shared segment header {got!r} does not match the handshake "
                                f"(n = {self.n}, m = {self.m}, {self.size} bytes)")


def _recv_exact(sock: socket.socket, view: memoryview, what: str, timeout: float | None = None,
                spin: float | None = None) -> None:
    """Fill ``view`` from ``sock`` (a blocking socket without its own timeout).

    Polls with non-blocking reads for up to ``spin`` seconds (default `SPIN_BEFORE_BLOCK_S`), then
    waits in ``select`` until data arrives or ``timeout`` seconds (None: forever) have passed since
    the call.
    """
    got = 0
    n = len(view)
    spin_until = time.perf_counter() + (SPIN_BEFORE_BLOCK_S if spin is None else spin)
    deadline = None if timeout is None else time.monotonic() + timeout
    while got < n:
        try:
            k = sock.recv_into(view[got:], n - got, socket.MSG_DONTWAIT)
        except BlockingIOError:
            if time.perf_counter() < spin_until:
                continue
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                raise LinkTimeout(f"no {what} from the peer within {timeout} s") from None
            select.select([sock], [], [], remaining)
            continue
        except (ConnectionResetError, BrokenPipeError) as exc:
            raise PeerLost(f"the peer closed the lock-step link while waiting for {what}: {exc}") from None
        if k == 0:
            raise PeerLost(f"the peer closed the lock-step link while waiting for {what}")
        got += k


def controller_command(socket_path: str | Path, controller: str, params: Mapping[str, Any] | None = None,
                       robot: str | None = None, sample_time: float | None = None) -> list[str]:
    """The ``flexlink controller --link lockstep`` command line that serves ``controller``."""
    cmd = [sys.executable, "-m", "flexlink.cli", "controller", "--link", "lockstep",
           "--socket", str(socket_path), "--controller", controller]
    if robot is not None:
        cmd += ["--robot", robot]
    if sample_time is not None:
        cmd += ["--sample-time", repr(float(sample_time))]
    for k, v in (params or {}).items():
        cmd += ["--param", f"{k}={v!r}"]
    return cmd


def child_env() -> dict[str, str]:
    """Environment for a spawned controller: this checkout first on ``PYTHONPATH``."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT), *filter(None, [env.get("PYTHONPATH")])])
    return env


class LockstepPort:
    """Master-side `cosim.port.ControllerPort` of a controller process behind a Unix socket.

    Either connect to a running ``flexlink controller --link lockstep --socket PATH`` (give
    ``socket_path`` only) or spawn one (give ``controller`` and optionally ``params``, ``robot``,
    ``sample_time``): the process is started, the port connects as soon as the socket appears and
    the process is terminated by `close`.

    Parameters
    ----------
    socket_path : path
        Unix socket of the controller process.
    controller : str, optional
        Control-law name to spawn (``controller.registry.available``).
    params : mapping, optional
        ``make_law`` keywords of the spawned law.
    robot, sample_time : optional
        Passed to ``make_law`` in the spawned process.
    timeout : float
        Seconds to wait for one answer (and for the process to come up) before `LinkTimeout`.
    startup_timeout : float
        Seconds to wait for the controller's socket to appear.
    transport : {"auto", "shm", "socket"}
        Data path: shared memory when the controller offers it, else the socket (logged as a
        warning); shared memory or `ProtocolError`; the socket only.
    spin : float, optional
        Seconds each side spins (polls) before it blocks on the socket, sent to the controller
        (default `SPIN_BEFORE_BLOCK_S`; 0: every wait blocks and is woken by the doorbell; the
        controller caps it at `SPIN_MAX_S`).

    Attributes
    ----------
    transport : str
        ``"shm"`` or ``"socket"``: the data path in use.
    stats : dict
        The data path, the spin budget and, on shared memory, this side's wait counters
        (`hil.shm_channel.Endpoint`: waits blocked, doorbells sent, woken, late wake-ups, yields).

    Raises
    ------
    LinkTimeout, PeerLost, ControllerFailed
        From `exchange` when the process hangs, dies or its law raises.
    """

    def __init__(self, socket_path: str | Path, controller: str | None = None,
                 params: Mapping[str, Any] | None = None, robot: str | None = None,
                 sample_time: float | None = None, timeout: float = 5.0,
                 startup_timeout: float = 30.0, transport: str = "auto", spin: float | None = None) -> None:
        if transport not in TRANSPORTS:
            raise ValueError(f"transport {transport!r}: choose one of {', '.join(TRANSPORTS)}")
        self.socket_path = Path(socket_path)
        self.timeout = float(timeout)
        self.spin = SPIN_BEFORE_BLOCK_S if spin is None else max(0.0, min(float(spin), SPIN_MAX_S))
        self._want = transport
        self.transport = "socket"
        self.process: subprocess.Popen | None = None
        self._sock: socket.socket | None = None
        self._ep: Endpoint | None = None
        self._dreq: memoryview | None = None
        self._mm: Any = None
        if controller is not None:
            if self.socket_path.exists():
                self.socket_path.unlink()
            remove_stale_sockets(self.socket_path.parent, tempfile.gettempdir())
            cmd = controller_command(self.socket_path, controller, params, robot, sample_time)
            logger.info("spawning %s", " ".join(cmd))
            self.process = subprocess.Popen(cmd, env=child_env(), stdin=subprocess.DEVNULL)
        try:
            self._connect(startup_timeout)
        except BaseException:
            self.close()
            raise

    def _connect(self, startup_timeout: float) -> None:
        deadline = time.monotonic() + startup_timeout
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        while True:
            if self.process is not None and self.process.poll() is not None:
                raise PeerLost(f"controller process exited with status {self.process.returncode} before "
                               f"listening on {self.socket_path} (see its error output above)")
            try:
                sock.connect(str(self.socket_path))
                break
            except (FileNotFoundError, ConnectionRefusedError):
                if time.monotonic() > deadline:
                    sock.close()
                    raise LinkTimeout(f"no controller listening on {self.socket_path} after "
                                      f"{startup_timeout} s; start 'flexlink controller --link lockstep "
                                      f"--socket {self.socket_path} --controller NAME'") from None
                time.sleep(0.02)
        sock.settimeout(None)  # blocking; _recv_exact and the shm endpoint keep the deadlines
        self._sock = sock
        flags = 0 if self._want == "socket" else FLAG_SHM
        sock.sendall(_HELLO.pack(MAGIC, VERSION) + _HELLO2.pack(flags, self.spin))
        hdr = bytearray(_LEN.size)
        handshake_timeout = max(self.timeout, startup_timeout)
        _recv_exact(sock, memoryview(hdr), "handshake", handshake_timeout)
        blob = bytearray(_LEN.unpack(hdr)[0])
        _recv_exact(sock, memoryview(blob), "handshake", handshake_timeout)
        spec = json.loads(blob.decode())
        self.spec = spec
        self.measured: tuple[str, ...] = tuple(spec["measured"])
        self.commands: tuple[str, ...] = tuple(spec["commands"])
        self.sample_time: float | None = float(spec["sample_time"])
        n, m = len(self.measured), len(self.commands)
        if spec.get("transport") == "shm":
            self._attach(sock, _ShmLayout(n, m), int(spec["shm"]["size"]), handshake_timeout)
        elif flags & FLAG_SHM:
            self._no_shm(spec.get("shm_unavailable", "the controller did not offer it"))
        if self.transport == "socket":
            self._setup_socket(n, m)
        logger.info("connected to controller %s (pid %s) on %s, data path %s", spec["law"], spec["pid"],
                    self.socket_path, "shared memory" if self.transport == "shm" else "socket")

    def _no_shm(self, reason: str) -> None:
        if self._want == "shm":
            raise ProtocolError(f"lock-step link to {self.socket_path}: no shared memory ({reason})")
        logger.warning("lock-step link to %s: no shared memory (%s); using the socket data path",
                       self.socket_path, reason)

    def _attach(self, sock: socket.socket, layout: _ShmLayout, size: int, timeout: float) -> None:
        fd = shm_channel.recv_fd(sock, timeout)
        if fd is None:
            self._no_shm("the controller could not pass its segment (see its log)")
            return
        try:
            if size != layout.size:
                raise ProtocolError(f"shared segment of {size} bytes, expected {layout.size}")
            mm = shm_channel.attach_segment(fd, size)
            try:
                layout.check_header(mm)
            except BaseException:
                mm.close()
                raise
        except (OSError, ProtocolError) as exc:
            sock.sendall(b"K")
            self._no_shm(f"cannot map the controller's segment: {exc}")
            return
        finally:
            os.close(fd)  # the mapping keeps the memory; nothing else refers to it
        sock.sendall(b"S")
        n, m = layout.n, layout.m
        self._mm = mm
        self._layout = layout
        self._ep = ep = Endpoint(mm, sock, tx_off=layout.req, rx_off=layout.rsp, spin=self.spin,
                                 cpu_off=layout.CPUS, cpu_side=0)
        self._tx, self._rx = ep.tx, ep.rx
        self._mv = mv = memoryview(mm)
        r, q = layout.req, layout.rsp
        self._rpay = mv[q + layout.STATUS:q + layout.CMD]                      # status, message length
        self._dreq = mv[r + layout.T:r + layout.MEAS + 8 * n].cast("d")         # t, measured
        self._dcmd = mv[q + layout.CMD:q + layout.CMD + 8 * m].cast("d")        # commands
        self._msl = slice(1, 1 + n)
        mv[r + layout.OP] = OP_STEP
        self.transport = "shm"
        # no dispatch on the hot path: the instance's exchange is the data path's own
        self.exchange, self._shm_call = self._make_exchange_shm()  # type: ignore[method-assign]

    def _setup_socket(self, n: int, m: int) -> None:
        self._req = struct.Struct(f"<Bd{n}d")
        self._rsp = struct.Struct(f"<B{m}d")
        self._wbuf = bytearray(self._req.size)
        self._wbuf[0] = OP_STEP
        self._wmeas = np.frombuffer(self._wbuf, dtype="<f8", count=n, offset=9)
        self._rbuf = bytearray(self._rsp.size)
        self._rview = memoryview(self._rbuf)
        self._rcmd = np.frombuffer(self._rbuf, dtype="<f8", count=m, offset=1)
        self.exchange = self._exchange_socket  # type: ignore[method-assign]

    # -- shared-memory data path ------------------------------------------------------------------
    def _make_exchange_shm(self) -> tuple[Any, Any]:
        """`exchange` of the shared-memory data path and the call of the other ops: closures over
        the views and the sequence number (a local lookup is cheaper than an attribute)."""
        # memoryviews only: `_release_shm` releases them, so that the mapping closes even while
        # something still holds this closure (a numpy view would keep it open)
        ep, tx, rx, dreq, msl, rpay, dcmd, mv = (self._ep, self._tx, self._rx, self._dreq, self._msl,
                                                 self._rpay, self._dcmd, self._mv)
        op_at = self._layout.req + self._layout.OP
        seq = 0  # the segment is fresh: the controller has seen no request yet
        last_out: Any = None
        writer: Any = None

        def exchange(t: float, measured: np.ndarray, out: np.ndarray) -> None:
            nonlocal seq, last_out, writer
            try:
                dreq[0] = t
            except ValueError:  # released by close()
                raise PeerLost("the lock-step link is closed") from None
            try:
                dreq[msl] = measured
            except (TypeError, ValueError):  # not a contiguous float64 vector: numpy converts
                dreq[msl] = np.ascontiguousarray(measured, dtype=np.float64).reshape(-1)
            s = seq = (seq + 1) & 0xFF
            tx[0] = s                  # publish (Endpoint.publish, inlined)
            if tx[1]:
                ep.ring()
            if rx[0] != s:
                try:
                    ep.wait_for(s, self.timeout, "commands")
                except LinkTimeout:
                    raise LinkTimeout(self._dead(f"the controller process did not answer within "
                                                 f"{self.timeout} s")) from None
                except PeerLost:
                    raise PeerLost(self._dead("the controller process closed the lock-step link")) from None
            if rpay[0]:                # status != STATUS_OK
                self._raise_failed()
            if out is last_out:
                writer[:] = dcmd
            else:
                last_out, writer = out, self._bind_out(out)

        def call(op: int, timeout: float) -> None:
            """One request of another op (reset, close) and its answer."""
            nonlocal seq
            try:
                mv[op_at] = op
            except ValueError:
                raise PeerLost("the lock-step link is closed") from None
            s = seq = (seq + 1) & 0xFF
            ep.publish(s)
            try:
                ep.wait_for(s, timeout, "commands")
            except LinkTimeout:
                raise LinkTimeout(self._dead(f"the controller process did not answer within {timeout} s")) from None
            except PeerLost:
                raise PeerLost(self._dead("the controller process closed the lock-step link")) from None
            mv[op_at] = OP_STEP  # read by the controller: steps need not write it
            if rpay[0]:
                self._raise_failed()

        return exchange, call

    def _bind_out(self, out: np.ndarray) -> Any:
        """Copy the commands into a new ``out`` array; returns a writer of it for the next steps
        (a memoryview: one memcpy; numpy for any other array)."""
        writer: Any = _NumpyCopy(out)
        writer[:] = self._dcmd
        try:
            view = memoryview(out)
            if view.format == "d" and view.ndim == 1 and view.c_contiguous and not view.readonly:
                writer = view
            else:
                view.release()
        except TypeError:
            pass
        return writer

    def _raise_failed(self) -> None:
        lay = self._layout
        k = lay.MSG_LEN_S.unpack_from(self._mm, lay.rsp + lay.MSG_LEN)[0]
        text = bytes(self._mv[lay.msg:lay.msg + min(k, lay.msg_cap)]).decode(errors="replace")
        raise ControllerFailed(f"control law {self.spec['law']} failed in its process: {text}")

    def _release_shm(self) -> None:
        ep, self._ep = self._ep, None
        if ep is None:
            return
        ep.release()
        for view in (self._rpay, self._dreq, self._dcmd, self._mv):
            view.release()  # a later exchange fails on them: PeerLost("... closed")
        mm, self._mm = self._mm, None
        try:
            mm.close()
        except BufferError:
            pass

    @property
    def stats(self) -> dict[str, Any]:
        """Data path and, on shared memory, this side's wait counters (`hil.shm_channel.Endpoint`)."""
        return {"transport": self.transport, "spin": self.spin, **(self._ep.stats if self._ep else {})}

    # -- socket data path -------------------------------------------------------------------------
    def _exchange_socket(self, t: float, measured: np.ndarray, out: np.ndarray) -> None:
        struct.pack_into("<d", self._wbuf, 1, t)
        self._wmeas[:] = measured
        self._call(OP_STEP)
        out[:] = self._rcmd

    def _call(self, op: int) -> None:
        sock = self._sock
        if sock is None:
            raise PeerLost("the lock-step link is closed")
        try:
            sock.sendall(self._wbuf)
        except (BrokenPipeError, ConnectionResetError, OSError) as exc:
            raise PeerLost(self._dead(f"cannot send to the controller process: {exc}")) from None
        try:
            _recv_exact(sock, self._rview, "commands", self.timeout, self.spin)
        except LinkTimeout:
            raise LinkTimeout(self._dead(f"the controller process did not answer within {self.timeout} s")) from None
        except PeerLost:
            raise PeerLost(self._dead("the controller process closed the lock-step link")) from None
        if self._rbuf[0] != STATUS_OK:
            hdr = bytearray(_LEN.size)
            _recv_exact(sock, memoryview(hdr), "error message", self.timeout)
            text = bytearray(_LEN.unpack(hdr)[0])
            _recv_exact(sock, memoryview(text), "error message", self.timeout)
            raise ControllerFailed(f"control law {self.spec['law']} failed in its process: {text.decode()}")

    # -- both -------------------------------------------------------------------------------------
    def _dead(self, what: str) -> str:
        if self.process is not None:
            try:
                self.process.wait(timeout=0.2)
            except subprocess.TimeoutExpired:
                pass
            if self.process.returncode is not None:
                return f"{what} (process {self.process.pid} exited with status {self.process.returncode})"
        return f"{what} (socket {self.socket_path})"

    def reset(self) -> None:
        """Reset the law in the controller process."""
        if self.transport == "shm":
            self._shm_call(OP_RESET, self.timeout)
            return
        self._wbuf[0] = OP_RESET
        self._call(OP_RESET)
        self._wbuf[0] = OP_STEP

    def exchange(self, t: float, measured: np.ndarray, out: np.ndarray) -> None:
        """One lock-step request/response: measured at ``t`` out, commands back into ``out``.

        Replaced per instance by the data path's own method once connected (see `_connect`).
        """
        raise PeerLost("the lock-step link is not connected")

    def close(self) -> None:
        """Close the link (the controller process exits) and reap a spawned process."""
        if self._ep is not None:
            try:
                self._shm_call(OP_CLOSE, 1.0)
            except (LinkError, OSError):
                pass
            self._release_shm()
        sock, self._sock = self._sock, None
        if sock is not None:
            if self.transport == "socket" and hasattr(self, "_wbuf"):
                try:
                    self._wbuf[0] = OP_CLOSE
                    sock.settimeout(1.0)
                    sock.sendall(self._wbuf)
                    sock.recv(self._rsp.size)
                except OSError:
                    pass
            sock.close()
        if self.process is not None:
            try:
                self.process.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()

    def __enter__(self) -> "LockstepPort":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


from hil.lockstep_server import serve_lockstep  # noqa: E402, F401  (re-exported: the controller side)
