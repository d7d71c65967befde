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

``udp_multicast`` (python-can's interface: one UDP datagram per frame, no server process) is opened as
`LoopbackUdpMulticastBus`, whatever the configuration: python-can's class with its socket pinned to
the loopback interface, so no frame and no IGMP report ever leaves this host -- TTL 0
(``IP_MULTICAST_TTL``: the kernel transmits a TTL-0 multicast datagram on no link), the outgoing
interface 127.0.0.1 (``IP_MULTICAST_IF``), the group joined on ``lo`` only (``IP_ADD_MEMBERSHIP``
with 127.0.0.1, never ``INADDR_ANY``, which would join it on the interface of the default route), the
socket bound to the group address and ``IP_MULTICAST_ALL`` off (no datagram of another group).
`loopback_check` reads these back (and the kernel's ``/proc/net/igmp``) for tests and benchmarks.
Only IPv4 groups (224.0.0.0/4) are accepted. Frames are python-can's msgpack datagrams, so any
python-can ``udp_multicast`` node on this host with the same group and port can join.
"""

from __future__ import annotations

import ipaddress
import logging
import os
import socket
import struct
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import can
from can.interfaces.udp_multicast.bus import GeneralPurposeUdpMulticastBus, UdpMulticastBus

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


LOOPBACK = "127.0.0.1"
DEFAULT_MULTICAST_GROUP = "239.74.163.2"
"""python-can's default IPv4 group (administratively scoped); give each session its own port."""
SO_TIMESTAMPNS = 35
IP_MULTICAST_ALL = getattr(socket, "IP_MULTICAST_ALL", 49)


class _LoopbackMulticastSocket(GeneralPurposeUdpMulticastBus):
    """python-can's multicast socket handler, the socket built for the loopback interface only."""

    def _create_socket(self, address_family: socket.AddressFamily) -> socket.socket:
        if address_family != socket.AF_INET:
            raise OSError("the loopback multicast bus is IPv4 only")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, struct.pack("@I", 0))
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(LOOPBACK))
            if sys.platform.startswith("linux"):
                sock.setsockopt(socket.IPPROTO_IP, IP_MULTICAST_ALL, 0)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if hasattr(socket, "SO_REUSEPORT"):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            try:
                sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                self.timestamp_nanosecond = True
            except OSError:
                self.timestamp_nanosecond = False
            sock.bind((self.group, self.port))
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                            socket.inet_aton(self.group) + socket.inet_aton(LOOPBACK))
            return sock
        except OSError as exc:
            sock.close()
            raise can.CanInitializationError(f"cannot open a loopback multicast socket on "
                                             f"{self.group}:{self.port}: {exc}") from exc


class LoopbackUdpMulticastBus(UdpMulticastBus):
    """python-can's ``udp_multicast`` bus kept on this host (see the module docstring).

    Parameters
    ----------
    channel : str
        IPv4 multicast group (default `DEFAULT_MULTICAST_GROUP`).
    port : int
        UDP port (python-can's default 43113; sessions running side by side need their own).
    fd : bool
        Carry CAN FD frames (default True, as python-can).
    hop_limit : int
        Must be 0 (the TTL is always 0 here; anything else is refused rather than ignored).
    """

    def __init__(self, channel: str | None = None, port: int = 43113, hop_limit: int = 0,
                 receive_own_messages: bool = False, fd: bool = True, **kwargs: Any) -> None:
        group = DEFAULT_MULTICAST_GROUP if channel in (None, "") else str(channel)
        try:
            addr = ipaddress.ip_address(group)
        except ValueError:
            addr = None
        if addr is None or addr.version != 4 or not addr.is_multicast:
            raise LinkError(f"udp_multicast channel {group!r}: give an IPv4 multicast group (224.0.0.0/4), "
                            f"e.g. {DEFAULT_MULTICAST_GROUP}; flexlink keeps this bus on the loopback interface")
        if int(hop_limit) != 0:
            raise LinkError(f"udp_multicast hop_limit={hop_limit}: flexlink keeps this bus on this host (TTL 0); "
                            "use a real CAN interface between machines")
        if receive_own_messages:
            raise LinkError("udp_multicast: receive_own_messages is not supported")
        from can.interfaces.udp_multicast.utils import is_msgpack_installed

        is_msgpack_installed()
        can.BusABC.__init__(self, group, **kwargs)
        self._multicast = _LoopbackMulticastSocket(group, int(port), 0)
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20
        self.channel_info = f"udp_multicast {group}:{int(port)} on the loopback interface (TTL 0)"


def loopback_check(bus: Any) -> dict[str, Any]:
    """How a `LoopbackUdpMulticastBus` (or a `LinkBus` on one) is confined, read back from its socket
    and the kernel: ``{"multicast_if", "ttl", "loop", "group", "joined_on": [devices]}``."""
    inner = getattr(bus, "bus", bus)
    sock = inner._multicast._socket
    group = inner._multicast.group
    ttl = struct.unpack("@I", sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 4))[0] & 0xFF
    return {
        "group": group,
        "multicast_if": socket.inet_ntoa(sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, 4)),
        "ttl": ttl,
        "loop": sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP),
        "bound_to": sock.getsockname(),
        "joined_on": igmp_devices(group),
    }


def igmp_devices(group: str) -> list[str]:
    """Network devices on which this host is a member of IPv4 multicast ``group`` (/proc/net/igmp)."""
    want = f"{struct.unpack('<I', socket.inet_aton(group))[0]:08X}"
    devices: list[str] = []
    try:
        lines = Path("/proc/net/igmp").read_text().splitlines()[1:]
    except OSError:
        return devices
    device = None
    for line in lines:
        if not line.startswith("\t") and not line.startswith(" "):
            parts = line.split()
            device = parts[1] if len(parts) > 1 else None
        elif line.split() and line.split()[0] == want and device and device not in devices:
            devices.append(device)
    return devices


def open_bus(interface: str | None = None, channel: str | None = None, bitrate: int | None = None,
             log: str | Path | None = None, **config: Any) -> LinkBus:
    """Open a bus; options left None come from python-can's configuration (can.rc, environment).
    ``udp_multicast`` is opened as `LoopbackUdpMulticastBus` (this host only).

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
        resolved = can.util.load_config(config=dict(kwargs))
        if resolved.get("interface") == "udp_multicast":
            options = {k: v for k, v in resolved.items() if k not in ("interface", "bitrate", "data_bitrate")}
            bus: can.BusABC = LoopbackUdpMulticastBus(**options)
        else:
            bus = can.Bus(**kwargs)
    except LinkError:
        raise
    except (*BUS_ERRORS, ValueError, ImportError, NotImplementedError, TypeError) as exc:
        raise BusLost(
            f"cannot open CAN bus (interface={interface!r}, channel={channel!r}): {type(exc).__name__}: "
            f"{exc}; give --interface/--channel or configure python-can (can.rc, CAN_INTERFACE)"
        ) from exc
    return LinkBus(bus, log=log)


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A TCP (or, with ``socket.SOCK_DGRAM``, UDP) port free on 127.0.0.1 right now."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


#: How the server process starts: it asks the kernel to SIGKILL it when the process that started it
#: dies (Linux ``prctl(PR_SET_PDEATHSIG)``; a parent that is already gone ends it at once), then runs
#: ``python -m can_remote`` with the remaining arguments. So a rig killed with SIGKILL takes its bus
#: server with it instead of leaving it listening.
_SERVER_BOOT = """
import os, runpy, signal, sys
parent = int(sys.argv[1])
try:
    import ctypes
    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
except (OSError, AttributeError):
    pass  # not Linux: the server outlives a killed parent
if os.getppid() != parent:
    sys.exit(0)
sys.argv = ["can_remote", *sys.argv[2:]]
runpy.run_module("can_remote", run_name="__main__", alter_sys=True)
"""


class RemoteBusServer:
    """A python-can-remote server on a virtual channel, bound to 127.0.0.1 only, that dies with the
    process that started it (SIGKILL included, Linux).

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
        cmd = [sys.executable, "-c", _SERVER_BOOT, str(os.getpid()), "--interface=virtual",
               f"--channel={self.channel}", "-H", "127.0.0.1", "-p", str(self.port)]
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
