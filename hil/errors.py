"""Exceptions of the ``hil`` layer; all derive from `LinkError`.

``flexlink/cli.py`` prints any `LinkError` as one clean line, so every message names the link,
the frame or the peer that is wrong and what to do about it. Each class also inherits the built-in
exception that fits, so code that does not know this package can still catch it.
"""

from __future__ import annotations


class LinkError(Exception):
    """Base class of every error raised on purpose by :mod:`hil`."""


class LinkTimeout(LinkError, TimeoutError):
    """The peer did not answer within the link's timeout (dead process, stalled rig, lost bus)."""


class PeerLost(LinkError, ConnectionError):
    """The peer closed the link or died (socket closed, process exited, bus server gone)."""


class BusLost(PeerLost):
    """The CAN bus itself failed (python-can error or the remote bus server went away)."""


class FrameRejected(LinkError, ValueError):
    """A received frame failed a check (length, CRC, alive counter, signal range) and was dropped.

    Attributes
    ----------
    frame : str
        Message name of the DBC (or ``"0x..."`` for an unknown id).
    reason : str
        ``"length"``, ``"crc"``, ``"repeated"``, ``"sequence"``, ``"range"`` or ``"decode"``.
    """

    def __init__(self, message: str, frame: str, reason: str) -> None:
        super().__init__(message)
        self.frame = frame
        self.reason = reason


class ProtocolError(LinkError, ValueError):
    """A value cannot be sent as asked (out of its DBC range, unknown signal) or the peers disagree
    (sample time, robot, signal names)."""


class SafeStop(LinkError, RuntimeError):
    """A safety reaction was taken (0 V commanded or applied); the message says why.

    Attributes
    ----------
    code : str
        The fault code sent on the bus (``SENSOR_TIMEOUT``, ``COMMAND_TIMEOUT``, ``PEER_FAULT`` ...).
    """

    def __init__(self, message: str, code: str) -> None:
        super().__init__(message)
        self.code = code
