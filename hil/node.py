"""What the link's processes share besides the protocol: stopping on SIGINT/SIGTERM, atomic report
files, and the removal of files left by processes that died (temporary files, Unix sockets).

`StopSignals` turns SIGINT and SIGTERM into a flag that the node's loop checks at least every
heartbeat period, so that the node still sends its fault frame (``SHUTDOWN``) and its SAFE_STOP
heartbeat before it exits; SIGKILL cannot be caught and is covered by the peer's timeouts.

`write_text_atomic` writes a file under a temporary name in the same folder and renames it over
the target (``os.replace``): a reader, or a kill at any moment, sees the old file or the new one,
never a truncated one; temporary files left by a killed writer (named after its PID) are removed by
the next write into that folder.

`remove_stale_sockets` removes the lock-step link's Unix socket files (``flexlink-*.sock``) that no
process has bound any more (a controller or master killed with SIGKILL cannot unlink its socket);
``flexlink controller --link lockstep`` and `hil.lockstep.LockstepPort` call it when they start.
A socket file is stale when its path is not among the bound sockets the kernel lists in
``/proc/net/unix`` (Linux; elsewhere nothing is removed).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import stat
import tempfile
import threading
from pathlib import Path
from types import FrameType
from typing import Any

from cosim.extraction_folders import process_alive

logger = logging.getLogger(__name__)

TMP_MARK = ".tmp-"


class StopSignals:
    """Context manager: SIGINT and SIGTERM set `received` instead of ending the process.

    Installed only in the main thread (elsewhere Python cannot install handlers: the context
    manager then does nothing). The previous handlers come back on exit. A second signal of the
    same kind while the node is stopping raises ``KeyboardInterrupt`` (a stuck node can still be
    interrupted).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: str | None = None
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        if self.received is not None:
            raise KeyboardInterrupt(name)
        self.received = name
        logger.warning("%s received: stopping (fault frame SHUTDOWN, heartbeat SAFE_STOP)", name)

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old.clear()


def remove_stale_temp(folder: str | Path, name: str) -> list[Path]:
    """Remove ``folder/.NAME.tmp-PID`` files of processes that no longer run; returns them."""
    removed: list[Path] = []
    prefix = f".{name}{TMP_MARK}"
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for p in entries:
        if not p.name.startswith(prefix):
            continue
        try:
            pid = int(p.name[len(prefix):].split(".")[0])
        except ValueError:
            continue
        if pid != os.getpid() and not process_alive(pid):
            with contextlib.suppress(OSError):
                p.unlink()
                removed.append(p)
    if removed:
        logger.info("removed %d stale temporary file(s) of dead processes in %s", len(removed), folder)
    return removed


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary file in the same folder, fsync, rename).

    Returns the path. Stale temporary files of dead writers of the same name are removed first.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temp(path.parent, path.name)
    tmp = path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path


SOCKET_PATTERN = "flexlink-*.sock"


def bound_unix_paths() -> set[str] | None:
    """Paths of the Unix sockets bound on this host (``/proc/net/unix``; None where unknown)."""
    try:
        lines = Path("/proc/net/unix").read_text().splitlines()[1:]
    except OSError:
        return None
    out = set()
    for line in lines:
        parts = line.split(None, 7)
        if len(parts) == 8 and parts[7].startswith("/"):
            out.add(parts[7])
    return out


def remove_stale_sockets(*folders: str | Path) -> list[Path]:
    """Remove ``flexlink-*.sock`` socket files that no process has bound, in ``folders`` (default:
    the temporary folder); returns the removed paths."""
    bound = bound_unix_paths()
    if bound is None:
        return []
    removed: list[Path] = []
    seen: set[Path] = set()
    for folder in folders or (tempfile.gettempdir(),):
        try:
            base = Path(folder).resolve()
            candidates = list(base.glob(SOCKET_PATTERN))
        except OSError:
            continue
        for p in candidates:
            if p in seen:
                continue
            seen.add(p)
            try:
                if not stat.S_ISSOCK(p.lstat().st_mode) or str(p) in bound:
                    continue
                p.unlink()
            except OSError:
                continue
            removed.append(p)
    if removed:
        logger.info("removed %d stale lock-step socket(s) of dead processes: %s", len(removed),
                    ", ".join(str(p) for p in removed))
    return removed
