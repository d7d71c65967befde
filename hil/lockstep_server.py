"""The controller side of the lock-step link (`hil.lockstep`): accept one master, answer its steps.

`serve_lockstep` is what ``flexlink controller --link lockstep --socket PATH`` runs: it listens on
the Unix socket, makes the handshake, creates and passes the shared-memory segment when the master
wants it (`hil.shm_channel`), and then answers every request with the law's commands until the
master closes the link or disappears. The wire format and the design are documented in
`hil.lockstep`.
"""

from __future__ import annotations

import json
import logging
import math
import os
import socket
import struct
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from hil import shm_channel
from hil.node import remove_stale_sockets
from hil.errors import LinkTimeout, PeerLost, ProtocolError
from hil.lockstep import (
    _HELLO, _HELLO2, _LEN, _R16, FLAG_SHM, MAGIC, OP_CLOSE, OP_RESET, OP_STEP, SPIN_BEFORE_BLOCK_S, SPIN_MAX_S,
    STATUS_FAILED, STATUS_OK, VERSION, ControllerFailed, _recv_exact, _ShmLayout,
)
from hil.shm_channel import Endpoint

logger = logging.getLogger(__name__)


def _failure_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


# -- controller side -------------------------------------------------------------------------------
def serve_lockstep(law: Any, socket_path: str | Path, accept_timeout: float = 30.0,
                   ready: Any = None) -> int:
    """Serve ``law`` on ``socket_path`` to one master, until it closes the link.

    The data path is shared memory when the master asks for it and this host allows it
    (`hil.shm_channel.unavailable_reason`), else the socket; the spin budget is the master's.

    Parameters
    ----------
    law : controller.law.ControlLaw
    socket_path : path
        Unix socket path (created; an existing socket file is replaced, and stale ``flexlink-*.sock``
        files of dead processes in its folder and the temporary folder are removed).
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
    remove_stale_sockets(path.parent, tempfile.gettempdir())  # left by killed controllers and masters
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
    if magic != MAGIC or version not in (1, VERSION):
        raise ProtocolError(f"lock-step handshake {bytes(hello)!r}: expected {MAGIC!r} version {VERSION}")
    want_shm, spin = False, SPIN_BEFORE_BLOCK_S
    if version >= 2:
        ext = bytearray(_HELLO2.size)
        _recv_exact(conn, memoryview(ext), "handshake")
        flags, asked = _HELLO2.unpack(ext)
        want_shm = bool(flags & FLAG_SHM)
        if math.isfinite(asked) and asked >= 0.0:
            spin = min(asked, SPIN_MAX_S)
    spec: dict[str, Any] = {
        "measured": list(law.measured), "commands": list(law.commands),
        "sample_time": float(law.sample_time), "law": getattr(law, "name", type(law).__name__),
        "pid": os.getpid(), "spin": spin}
    n, m = len(law.measured), len(law.commands)
    layout = _ShmLayout(n, m)
    fd, mm = -1, None
    if want_shm:
        reason = shm_channel.unavailable_reason()
        if reason is None:
            try:
                fd, mm = shm_channel.create_segment(layout.size)
                layout.write_header(mm)
            except OSError as exc:
                reason = f"cannot create the shared segment: {exc}"
        if reason is not None:
            spec["shm_unavailable"] = reason
            logger.warning("lock-step link: no shared memory (%s); using the socket data path", reason)
    spec["transport"] = "socket" if mm is None else "shm"
    if mm is not None:
        spec["shm"] = {"size": layout.size}
    blob = json.dumps(spec).encode()
    conn.sendall(_LEN.pack(len(blob)) + blob)
    if mm is not None:
        try:
            shm_channel.send_fd(conn, fd)
            passed = True
        except (BrokenPipeError, ConnectionResetError) as exc:
            raise PeerLost(f"the master closed the lock-step link during the handshake: {exc}") from None
        except OSError as exc:  # SCM_RIGHTS refused here: say so, serve the socket data path
            logger.warning("lock-step link: cannot pass the shared memory to the master (%s); using the "
                           "socket data path", exc)
            shm_channel.send_no_fd(conn)
            passed = False
        finally:
            os.close(fd)  # the mappings keep the memory; nothing else refers to it
        if passed:
            ack = bytearray(1)
            _recv_exact(conn, memoryview(ack), "handshake")
            if ack == b"S":
                return _serve_shm(law, conn, mm, layout, spin)
            logger.warning("lock-step link: the master could not map the shared memory; using the socket "
                           "data path")
        mm.close()
    return _serve_socket(law, conn, n, m, spin)


def _serve_shm(law: Any, conn: socket.socket, mm: Any, layout: _ShmLayout, spin: float) -> int:
    """Serve requests published in the shared segment (lock-step: one in flight)."""
    ep = Endpoint(mm, conn, tx_off=layout.rsp, rx_off=layout.req, spin=spin, cpu_off=layout.CPUS, cpu_side=1)
    rx, tx = ep.rx, ep.tx
    mv = memoryview(mm)
    r, q = layout.req, layout.rsp
    tview = mv[r + layout.T:r + layout.T + 8].cast("d")
    status = mv[q + layout.STATUS:q + layout.STATUS + 1]
    measured = np.frombuffer(mm, dtype="<f8", count=layout.n, offset=r + layout.MEAS)
    # the law writes its own array, copied into the segment once, just before the publication: its
    # stores then do not bounce the line the master spins on (and it keeps its values like the
    # master's array does in process)
    out = np.zeros(layout.m)
    out_mv = memoryview(out)
    dcmd = mv[q + layout.CMD:q + layout.CMD + 8 * layout.m].cast("d")
    op_at = r + layout.OP
    step, step_op = law.step, OP_STEP
    pure, same_cpu, perf_counter, R16 = min(spin, shm_channel.PURE_SPIN_S), ep.same_cpu, time.perf_counter, _R16
    steps = 0
    seen = 0
    logger.info("lock-step link on shared memory (%d bytes, spin %.0f us)", layout.size, spin * 1e6)
    try:
        while True:
            s = rx[0]                        # the next request: Endpoint.wait_new, its pure spin
            if s == seen:                    # inlined (the return is on the critical path)
                t0 = now = perf_counter()
                if pure and not same_cpu():
                    end = t0 + pure
                    while now < end:
                        for _ in R16:
                            s = rx[0]
                            if s != seen:
                                break
                        else:
                            now = perf_counter()
                            continue
                        break
                if s == seen:
                    ep.seen = seen
                    s = ep.wait_new_rest(t0, None, "request")
            seen = s
            op = mv[op_at]
            if op == step_op:
                t = tview[0]
                try:
                    step(t, measured, out)
                except Exception as exc:  # the law's failure goes back to the master, whole
                    text = _failure_text(exc)
                    raw = text.encode()
                    if len(raw) > layout.msg_cap:
                        raw = raw[:layout.msg_cap - 16] + b" ... (truncated)"
                    mv[layout.msg:layout.msg + len(raw)] = raw
                    layout.MSG_LEN_S.pack_into(mm, q + layout.MSG_LEN, len(raw))
                    status[0] = STATUS_FAILED
                    ep.publish(s)
                    raise ControllerFailed(f"control law failed at t = {t:.6g} s: {text}") from exc
                dcmd[:] = out_mv
                tx[0] = s                    # publish (Endpoint.publish, inlined); status stays 0
                if tx[1]:
                    ep.ring()
                steps += 1
            elif op == OP_RESET:
                law.reset()
                out[:] = 0.0
                ep.publish(s)
            elif op == OP_CLOSE:
                ep.publish(s)
                logger.info("master closed the link after %d steps (waits blocked %d, doorbells sent %d, "
                            "late wake-ups %d)", steps, ep.blocked, ep.doorbells, ep.late)
                return steps
            else:
                raise ProtocolError(f"lock-step request with unknown op {op}")
    finally:
        del measured
        out_mv.release()
        dcmd.release()
        tview.release()
        status.release()
        ep.release()
        mv.release()
        try:
            mm.close()
        except BufferError:  # the law kept a view of measured/out: the mapping goes with it
            pass


def _serve_socket(law: Any, conn: socket.socket, n: int, m: int, spin: float) -> int:
    """Serve requests on the socket itself (the data path without shared memory)."""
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
        _recv_exact(conn, rview, "request", spin=spin)
        op = rbuf[0]
        if op == OP_STEP:
            t = struct.unpack_from("<d", rbuf, 1)[0]
            try:
                step(t, measured, out)
            except Exception as exc:  # the law's failure goes back to the master, whole
                msg = _failure_text(exc).encode()
                conn.sendall(bytes([STATUS_FAILED]) + bytes(8 * m) + _LEN.pack(len(msg)) + msg)
                raise ControllerFailed(f"control law failed at t = {t:.6g} s: {msg.decode()}") from exc
            wbuf[0] = STATUS_OK
            conn.sendall(wbuf)
            steps += 1
        elif op == OP_RESET:
            law.reset()
            out[:] = 0.0
            conn.sendall(zeros)
        elif op == OP_CLOSE:
            conn.sendall(zeros)
            logger.info("master closed the link after %d steps", steps)
            return steps
        else:
            raise ProtocolError(f"lock-step request with unknown op {op}")


# -- master side ----------------------------------------------------------------------------------


__all__ = ["serve_lockstep"]
