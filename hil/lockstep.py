"""Lock-step link: the controller in its own OS process, one request/response per step over a
Unix domain socket.

Wire format (all little-endian, native doubles are IEEE 754 binary64 on every supported host, so
values cross the link bit for bit):

* handshake -- the master sends ``b"FLXL" + u16 version``; the controller answers with
  ``u32 length`` + a UTF-8 JSON object ``{"measured": [...], "commands": [...], "sample_time": Ts,
  "law": name, "pid": pid}``;
* each step -- request ``u8 op, f64 t, f64 measured[n]`` (op 1 = step, 2 = reset, 3 = close),
  response ``u8 status, f64 commands[m]`` (status 0 = ok; 1 = the law raised: ``u32 length`` +
  UTF-8 message follow). Reset and close answer with ``status, zeros``.

Why a Unix domain socket rather than shared memory (measured by ``bench/link.py`` on this 2-core
host, one step's message between two Python processes, round trip p50 / p99): Unix socket with a
blocking reader 12-36 / 20-90 us (the kernel wake-up dominates, more on an idle host); shared memory
with a spinning waiter ~0.5-0.7 / 1-3 us (p99 of milliseconds when the two sides do not each have a
core); shared memory with a blocking semaphore pair 5-50 / 9-100 us. We take the socket and poll it
with non-blocking reads for `SPIN_BEFORE_BLOCK_S` before blocking (~8 us round trip when both sides
poll), because

* a socket reports the controller's death at once (EOF / ECONNRESET on the next read); a semaphore
  wait only ends at its timeout, and a SIGKILLed peer leaves its segment in /dev/shm;
* unbounded spinning burns a core per waiting side (the host has two, shared) and is forbidden under
  SCHED_FIFO (RT throttling stalls the process); the bounded poll falls back to blocking;
* a socket lets the master connect to a controller started separately (another terminal, another
  user), the same way the CAN link does.

The whole link costs ~10-15 us per step: 2-DOF ratio ~1.3 to in process (~35-45x real time), 1-DOF
ratio 1.1-2.3 (its in-process step is only ~25 us); see ``bench/link.py``.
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
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from hil.errors import LinkError, LinkTimeout, PeerLost, ProtocolError

logger = logging.getLogger(__name__)

MAGIC = b"FLXL"
VERSION = 1
OP_STEP, OP_RESET, OP_CLOSE = 1, 2, 3
STATUS_OK, STATUS_FAILED = 0, 1
_HELLO = struct.Struct("<4sH")
_LEN = struct.Struct("<I")
REPO_ROOT = Path(__file__).resolve().parents[1]


class ControllerFailed(LinkError, RuntimeError):
    """The control law raised inside the controller process (its message is passed on)."""


#: How long a waiting side polls the socket before it blocks in the kernel [s]. Waking a blocked
#: process costs ~20-60 us on an idle 2-core host (more than the 2-DOF step itself); polling with
#: non-blocking reads answers in a few us. The budget bounds the CPU a waiting side burns per step.
SPIN_BEFORE_BLOCK_S = 200e-6


def _recv_exact(sock: socket.socket, view: memoryview, what: str, timeout: float | None = None) -> None:
    """Fill ``view`` from ``sock`` (a blocking socket without its own timeout).

    Polls with non-blocking reads for up to `SPIN_BEFORE_BLOCK_S`, then waits in ``select`` until
    data arrives or ``timeout`` seconds (None: forever) have passed since the call.
    """
    got = 0
    n = len(view)
    spin_until = time.perf_counter() + SPIN_BEFORE_BLOCK_S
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


# -- controller side -------------------------------------------------------------------------------
def serve_lockstep(law: Any, socket_path: str | Path, accept_timeout: float = 30.0,
                   ready: Any = None) -> int:
    """Serve ``law`` on ``socket_path`` to one master, until it closes the link.

    Parameters
    ----------
    law : controller.law.ControlLaw
    socket_path : path
        Unix socket path (created; an existing socket file is replaced).
    accept_timeout : float
        Seconds to wait for the master to connect.
    ready : callable, optional
        Called once the socket listens (tests, ``--ready-file``).

    Returns
    -------
    int
        Steps served.

    Raises
    ------
    LinkTimeout
        No master connected in time.
    PeerLost
        The master went away without closing the link.
    """
    path = Path(socket_path)
    if path.exists() or path.is_symlink():
        path.unlink()
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        server.bind(str(path))
        server.listen(1)
        server.settimeout(accept_timeout)
        if ready is not None:
            ready()
        logger.info("controller %s listening on %s", getattr(law, "name", type(law).__name__), path)
        try:
            conn, _ = server.accept()
        except socket.timeout:
            raise LinkTimeout(f"no master connected to {path} within {accept_timeout} s") from None
        with conn:
            return _serve_connection(law, conn)
    finally:
        server.close()
        try:
            path.unlink()
        except FileNotFoundError:
            pass


def _serve_connection(law: Any, conn: socket.socket) -> int:
    conn.settimeout(None)
    hello = bytearray(_HELLO.size)
    _recv_exact(conn, memoryview(hello), "handshake")
    magic, version = _HELLO.unpack(hello)
    if magic != MAGIC or version != VERSION:
        raise ProtocolError(f"lock-step handshake {bytes(hello)!r}: expected {MAGIC!r} version {VERSION}")
    spec = {"measured": list(law.measured), "commands": list(law.commands),
            "sample_time": float(law.sample_time), "law": getattr(law, "name", type(law).__name__),
            "pid": os.getpid()}
    blob = json.dumps(spec).encode()
    conn.sendall(_LEN.pack(len(blob)) + blob)
    n, m = len(law.measured), len(law.commands)
    req = struct.Struct(f"<Bd{n}d")
    rsp = struct.Struct(f"<B{m}d")
    rbuf = bytearray(req.size)
    rview = memoryview(rbuf)
    measured = np.frombuffer(rbuf, dtype="<f8", count=n, offset=9)
    wbuf = bytearray(rsp.size)
    out = np.frombuffer(wbuf, dtype="<f8", count=m, offset=1)
    zeros = rsp.pack(STATUS_OK, *([0.0] * m))
    steps = 0
    step = law.step
    while True:
        _recv_exact(conn, rview, "request")
        op = rbuf[0]
        if op == OP_STEP:
            t = struct.unpack_from("<d", rbuf, 1)[0]
            try:
                step(t, measured, out)
            except Exception as exc:  # the law's failure goes back to the master, whole
                msg = f"{type(exc).__name__}: {exc}".encode()
                conn.sendall(bytes([STATUS_FAILED]) + bytes(8 * m) + _LEN.pack(len(msg)) + msg)
                raise ControllerFailed(f"control law failed at t = {t:.6g} s: {msg.decode()}") from exc
            wbuf[0] = STATUS_OK
            conn.sendall(wbuf)
            steps += 1
        elif op == OP_RESET:
            law.reset()
            conn.sendall(zeros)
        elif op == OP_CLOSE:
            conn.sendall(zeros)
            logger.info("master closed the link after %d steps", steps)
            return steps
        else:
            raise ProtocolError(f"lock-step request with unknown op {op}")


# -- master side ----------------------------------------------------------------------------------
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

    Raises
    ------
    LinkTimeout, PeerLost, ControllerFailed
        From `exchange` when the process hangs, dies or its law raises.
    """

    def __init__(self, socket_path: str | Path, controller: str | None = None,
                 params: Mapping[str, Any] | None = None, robot: str | None = None,
                 sample_time: float | None = None, timeout: float = 5.0,
                 startup_timeout: float = 30.0) -> None:
        self.socket_path = Path(socket_path)
        self.timeout = float(timeout)
        self.process: subprocess.Popen | None = None
        self._sock: socket.socket | None = None
        if controller is not None:
            if self.socket_path.exists():
                self.socket_path.unlink()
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
        sock.settimeout(None)  # blocking; _recv_exact keeps the deadlines
        self._sock = sock
        sock.sendall(_HELLO.pack(MAGIC, VERSION))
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
        self._req = struct.Struct(f"<Bd{n}d")
        self._rsp = struct.Struct(f"<B{m}d")
        self._wbuf = bytearray(self._req.size)
        self._wbuf[0] = OP_STEP
        self._wmeas = np.frombuffer(self._wbuf, dtype="<f8", count=n, offset=9)
        self._rbuf = bytearray(self._rsp.size)
        self._rview = memoryview(self._rbuf)
        self._rcmd = np.frombuffer(self._rbuf, dtype="<f8", count=m, offset=1)
        logger.info("connected to controller %s (pid %s) on %s", spec["law"], spec["pid"], self.socket_path)

    def _call(self, op: int) -> None:
        sock = self._sock
        if sock is None:
            raise PeerLost("the lock-step link is closed")
        try:
            sock.sendall(self._wbuf)
        except (BrokenPipeError, ConnectionResetError, OSError) as exc:
            raise PeerLost(self._dead(f"cannot send to the controller process: {exc}")) from None
        try:
            _recv_exact(sock, self._rview, "commands", self.timeout)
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
        self._wbuf[0] = OP_RESET
        self._call(OP_RESET)
        self._wbuf[0] = OP_STEP

    def exchange(self, t: float, measured: np.ndarray, out: np.ndarray) -> None:
        """One lock-step request/response: measured at ``t`` out, commands back into ``out``."""
        struct.pack_into("<d", self._wbuf, 1, t)
        self._wmeas[:] = measured
        self._call(OP_STEP)
        out[:] = self._rcmd

    def close(self) -> None:
        """Close the link (the controller process exits) and reap a spawned process."""
        sock, self._sock = self._sock, None
        if sock is not None:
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


