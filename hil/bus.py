"""Opening a python-can bus the python-can way, recording it, and a local python-can-remote server.

`open_bus` passes only the options given on the command line to `can.Bus`, so everything else comes
from python-can's own configuration (``~/can.rc``, ``can.ini``, ``CAN_INTERFACE`` / ``CAN_CHANNEL``
/ ``CAN_BITRATE``): a real rig on SocketCAN, PCAN, Kvaser or Vector works without code changes.
`LinkBus` wraps the bus: every frame sent or received is written to an optional BLF/ASC log
(python-can writers) and every bus failure -- `can.CanError`, an OS error, or
``can_remote.websocket.WebsocketClosed`` when a python-can-remote server goes away -- becomes
`BusLost`.

`RemoteBusServer` starts ``python -m can_remote --interface=virtual`` bound to 127.0.0.1 on a free
port: the inter-process bus of machines without SocketCAN (tests, benchmarks, ``flexlink rig``).
"""

from __future__ import annotations

import logging
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import can

from hil.errors import BusLost, LinkError

logger = logging.getLogger(__name__)


def _bus_errors() -> tuple[type[BaseException], ...]:
    errors: list[type[BaseException]] = [can.CanError, OSError]
    try:
        from can_remote.websocket import WebsocketClosed
    except ImportError:  # python-can-remote not installed: no remote buses either
        pass
    else:
        errors.append(WebsocketClosed)
    return tuple(errors)


BUS_ERRORS = _bus_errors()


class LinkBus:
    """A python-can bus with BLF/ASC recording and our exceptions.

    Parameters
    ----------
    bus : can.BusABC
    log : path, optional
        ``.blf`` or ``.asc`` file receiving every frame sent and received (``can.Logger``).
    """

    def __init__(self, bus: can.BusABC, log: str | Path | None = None) -> None:
        self.bus = bus
        self.description = str(getattr(bus, "channel_info", type(bus).__name__))
        self.writer: Any = None
        if log is not None:
            suffix = Path(log).suffix.lower()
            if suffix not in (".blf", ".asc"):
                raise LinkError(f"log file {log}: use a .blf or .asc file name")
            self.writer = can.Logger(str(log))
        self._closed = False

    def send(self, msg: can.Message) -> None:
        """Send ``msg`` (and record it)."""
        try:
            self.bus.send(msg)
        except BUS_ERRORS as exc:
            raise BusLost(f"CAN bus {self.description} lost while sending 0x{msg.arbitration_id:03x}: "
                          f"{type(exc).__name__}: {exc}") from exc
        if self.writer is not None:
            msg.timestamp = time.time()
            msg.is_rx = False
            self.writer.on_message_received(msg)

    def recv(self, timeout: float) -> can.Message | None:
        """The next frame within ``timeout`` [s], or None."""
        try:
            msg = self.bus.recv(max(timeout, 0.0))
        except BUS_ERRORS as exc:
            raise BusLost(f"CAN bus {self.description} lost: {type(exc).__name__}: {exc}") from exc
        if msg is not None and self.writer is not None:
            self.writer.on_message_received(msg)
        return msg

    def close(self) -> None:
        """Shut the bus down and close the log."""
        if self._closed:
            return
        self._closed = True
        try:
            self.bus.shutdown()
        except BUS_ERRORS as exc:  # the bus may already be gone: nothing left to release
            logger.debug("bus shutdown: %s", exc)
        except Exception as exc:  # noqa: BLE001 - some back-ends raise odd types on a dead link
            logger.debug("bus shutdown: %s", exc)
        if self.writer is not None:
            self.writer.stop()

    def __enter__(self) -> "LinkBus":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_bus(interface: str | None = None, channel: str | None = None, bitrate: int | None = None,
             log: str | Path | None = None, **config: Any) -> LinkBus:
    """Open a bus; options left None come from python-can's configuration (can.rc, environment).

    Raises
    ------
    BusLost
        python-can cannot open the bus (the message names interface and channel).
    """
    kwargs: dict[str, Any] = dict(config)
    if interface is not None:
        kwargs["interface"] = interface
    if channel is not None:
        kwargs["channel"] = channel
    if bitrate is not None:
        kwargs["bitrate"] = bitrate
    try:
        bus = can.Bus(**kwargs)
    except (*BUS_ERRORS, ValueError, ImportError, NotImplementedError) as exc:
        raise BusLost(
            f"cannot open CAN bus (interface={interface!r}, channel={channel!r}): {type(exc).__name__}: "
            f"{exc}; give --interface/--channel or configure python-can (can.rc, CAN_INTERFACE)"
        ) from exc
    return LinkBus(bus, log=log)


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class RemoteBusServer:
    """A python-can-remote server on a virtual channel, bound to 127.0.0.1 only.

    Parameters
    ----------
    port : int, optional
        TCP port (default: a free one).
    channel : str, optional
        Virtual channel name (default: unique).
    start_timeout : float
        Seconds to wait for the server to accept connections.
    rt_priority : int
        Run the server under SCHED_RR at this priority (0: normal scheduling); see
        `hil.pacing.set_realtime_priority`.
    """

    def __init__(self, port: int | None = None, channel: str | None = None, start_timeout: float = 10.0,
                 rt_priority: int = 0) -> None:
        self.port = free_port() if port is None else int(port)
        self.channel = channel or f"flexlink-{uuid.uuid4().hex[:8]}"
        cmd = [sys.executable, "-m", "can_remote", "--interface=virtual", f"--channel={self.channel}",
               "-H", "127.0.0.1", "-p", str(self.port)]
        self.process = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL)
        if rt_priority:
            from hil.pacing import set_realtime_priority

            try:
                set_realtime_priority(rt_priority, self.process.pid)
            except LinkError:
                self.stop()
                raise
        deadline = time.monotonic() + start_timeout
        while True:
            if self.process.poll() is not None:
                raise BusLost(f"python-can-remote server exited with status {self.process.returncode} "
                              f"(port {self.port}); is python-can-remote installed?")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    self.stop()
                    raise BusLost(f"python-can-remote server not accepting on 127.0.0.1:{self.port} "
                                  f"after {start_timeout} s") from None
                time.sleep(0.05)
        logger.info("python-can-remote server on %s (channel %s)", self.url, self.channel)

    @property
    def url(self) -> str:
        """Client channel string: ``ws://127.0.0.1:PORT/``."""
        return f"ws://127.0.0.1:{self.port}/"

    def cli_args(self) -> list[str]:
        """``--interface remote --channel URL`` for ``flexlink controller/rig``."""
        return ["--interface", "remote", "--channel", self.url]

    def open(self, log: str | Path | None = None) -> LinkBus:
        """A client bus on this server."""
        return open_bus("remote", self.url, log=log)

    def stop(self) -> None:
        """Stop the server (clients see the bus lost)."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()

    def __enter__(self) -> "RemoteBusServer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
