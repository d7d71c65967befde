"""Where a results store lives: a local folder or any fsspec URL, its ledger of rows and its lock.

`Location` wraps an fsspec file system: a plain path (or ``file://``) is the local file system;
``s3://bucket/campaign`` (with s3fs installed) and every other fsspec protocol work the same way.
Every file is written all or nothing (`Location.write_atomic`: a temporary name, then a rename;
locally with fsync and ``os.replace``).

The ledger (`open_ledger`) holds one JSON line per finished run attempt:

* local folders: ``rows.jsonl``, append-only, written and flushed per row (a killed process loses
  nothing), fsync'ed at most every `FSYNC_INTERVAL` seconds and at the end; a torn last line (a
  kill mid-write) is ignored on reading and cut off before the next append;
* other file systems (object stores cannot append): ``rows/<session>-<n>.jsonl`` segments, each
  written at once every `SEGMENT_ROWS` rows or `SEGMENT_INTERVAL` seconds and at the end (a
  killed client loses at most the rows of its last segment: those runs are simply redone).

`FolderLock` keeps two campaign processes out of one store: an ``flock``'ed ``.lock`` file naming
the holder's PID locally (the kernel frees it when the holder dies, so a stale lock is taken over),
``lock.json`` with host, PID and a heartbeat elsewhere.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import socket
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from campaigns.errors import ResultsStoreError
from cosim.extraction_folders import process_alive

logger = logging.getLogger(__name__)

ROWS_FILE = "rows.jsonl"
SEGMENTS_DIR = "rows"
LOCK_FILE = ".lock"
REMOTE_LOCK_FILE = "lock.json"
FSYNC_INTERVAL = 0.5
SEGMENT_ROWS = 256
SEGMENT_INTERVAL = 2.0
#: A remote lock whose heartbeat is older than this is stale [s].
REMOTE_LOCK_STALE = 300.0
_HEARTBEAT = 60.0
#: File systems that live in one process only: workers cannot write there themselves.
PROCESS_LOCAL = ("memory",)


class Location:
    """A results store root (see the module docstring).

    Parameters
    ----------
    target : str or path
        A local folder or an fsspec URL (``file:///shared/out``, ``s3://bucket/campaign`` ...).
    """

    def __init__(self, target: str | os.PathLike[str]) -> None:
        text = os.fspath(target)
        self.url = text
        self.is_url = "://" in text
        if not self.is_url:
            self.fs: Any = None
            self.local_path: Path | None = Path(text)
            self.root = str(self.local_path)
            return
        try:
            import fsspec  # noqa: PLC0415
            from fsspec.core import url_to_fs  # noqa: PLC0415
        except ImportError as exc:  # pragma: no cover - a declared dependency
            raise ResultsStoreError(f"store URL {text} needs fsspec ({exc}); pip install fsspec") from exc
        try:
            self.fs, root = url_to_fs(text)
        except (ImportError, ValueError) as exc:
            raise ResultsStoreError(f"cannot open store URL {text}: {exc}; install the fsspec implementation of "
                                    "its protocol (e.g. s3fs for s3://) or use a local folder") from exc
        del fsspec
        protocols = self.fs.protocol if isinstance(self.fs.protocol, tuple) else (self.fs.protocol,)
        self.local_path = Path(root) if {"file", "local"} & set(protocols) else None
        self.root = str(self.local_path) if self.local_path is not None else root.rstrip("/")
        self.protocols = protocols

    def __reduce__(self) -> tuple:
        return (Location, (self.url,))

    def __str__(self) -> str:
        return self.url

    @property
    def local(self) -> bool:
        """Whether the store is on the local file system (of this machine)."""
        return self.local_path is not None

    @property
    def shared(self) -> bool:
        """Whether workers write the series themselves: a URL (every worker reaches it) that is
        not process-local (``memory://``). A plain path: the client writes what workers return."""
        return self.is_url and not set(getattr(self, "protocols", ())) & set(PROCESS_LOCAL)

    def path(self, rel: str) -> str:
        """Full path of ``rel`` (``/``-separated) in the store."""
        if self.local_path is not None:
            return str(self.local_path / rel)
        return f"{self.root}/{rel}"

    def makedirs(self, rel: str = "") -> None:
        """Create folder ``rel`` (and the root)."""
        try:
            if self.local_path is not None:
                Path(self.path(rel) if rel else self.root).mkdir(parents=True, exist_ok=True)
            else:
                self.fs.makedirs(self.path(rel) if rel else self.root, exist_ok=True)
        except OSError as exc:
            raise ResultsStoreError(f"cannot create results folder {self.url}: {exc}") from exc

    def exists(self, rel: str) -> bool:
        """Whether ``rel`` exists."""
        if self.local_path is not None:
            return os.path.exists(self.path(rel))
        return bool(self.fs.exists(self.path(rel)))

    def read_bytes(self, rel: str) -> bytes:
        """The content of ``rel`` (`ResultsStoreError` when missing or unreadable)."""
        try:
            if self.local_path is not None:
                return Path(self.path(rel)).read_bytes()
            return bytes(self.fs.cat_file(self.path(rel)))
        except (OSError, FileNotFoundError) as exc:
            raise ResultsStoreError(f"cannot read {self.path(rel)}: {exc}") from exc

    def write_atomic(self, rel: str, data: bytes) -> None:
        """Write ``rel`` all or nothing."""
        try:
            if self.local_path is not None:
                from cosim.recording import atomic_write  # noqa: PLC0415

                atomic_write(Path(self.path(rel)), lambda f: f.write(data), binary=True)
                return
            tmp = self.path(f"{rel}.{uuid.uuid4().hex[:8]}.tmp")
            self.fs.pipe_file(tmp, data)
            self.fs.mv(tmp, self.path(rel))
        except OSError as exc:
            raise ResultsStoreError(f"cannot write {self.path(rel)}: {exc}") from exc

    def remove(self, rel: str) -> None:
        """Delete file ``rel`` if it exists."""
        try:
            if self.local_path is not None:
                os.unlink(self.path(rel))
            else:
                self.fs.rm_file(self.path(rel))
        except (OSError, FileNotFoundError):
            pass

    def list(self, rel: str) -> list[str]:
        """Names of the entries of folder ``rel`` (empty if it does not exist)."""
        try:
            if self.local_path is not None:
                return sorted(os.listdir(self.path(rel)))
            return sorted(p.rstrip("/").rsplit("/", 1)[-1] for p in self.fs.ls(self.path(rel), detail=False))
        except (OSError, FileNotFoundError):
            return []


# -- the ledger ----------------------------------------------------------------------------------------
class LocalLedger:
    """``rows.jsonl`` on a local file system (see the module docstring)."""

    def __init__(self, location: Location) -> None:
        self.location = location
        self.path = Path(location.path(ROWS_FILE))
        self._file: Any = None
        self._synced = 0.0

    def create(self) -> None:
        """Create an empty ledger if there is none."""
        if not self.path.exists():
            with open(self.path, "a"):
                pass

    def exists(self) -> bool:
        """Whether the ledger exists."""
        return self.path.is_file()

    def raw_lines(self) -> Iterator[tuple[int, bytes]]:
        """``(line number, bytes)`` of every complete line (a torn last line is skipped)."""
        try:
            with open(self.path, "rb") as f:
                n = 0
                for line in f:
                    n += 1
                    if line.endswith(b"\n"):
                        yield n, line
        except OSError as exc:
            raise ResultsStoreError(f"cannot read {self.path}: {exc}") from exc

    def append(self, line: bytes) -> None:
        """Append one line (written and flushed at once; fsync at most every `FSYNC_INTERVAL` s)."""
        if self._file is None:
            self._open()
        self._file.write(line)
        self._file.flush()
        now = time.monotonic()
        if now - self._synced >= FSYNC_INTERVAL:
            os.fsync(self._file.fileno())
            self._synced = now

    def _open(self) -> None:
        f = open(self.path, "r+b")
        f.seek(0, os.SEEK_END)
        size = f.tell()
        if size:
            f.seek(size - 1)
            if f.read(1) != b"\n":
                keep = _last_newline(f, size)
                logger.warning("%s: dropping a torn last line (%d bytes)", self.path, size - keep)
                f.truncate(keep)
        f.seek(0, os.SEEK_END)
        self._file = f

    def rewrite(self, lines: list[bytes]) -> None:
        """Replace the ledger by ``lines`` (atomically)."""
        self.close()
        self.location.write_atomic(ROWS_FILE, b"".join(lines))

    def close(self) -> None:
        """Fsync and close."""
        if self._file is not None:
            try:
                self._file.flush()
                os.fsync(self._file.fileno())
            finally:
                self._file.close()
                self._file = None


def _last_newline(f: Any, size: int) -> int:
    """Offset just after the last newline of file ``f`` of ``size`` bytes (0 if none)."""
    pos = size
    while pos > 0:
        start = max(0, pos - 65536)
        f.seek(start)
        chunk = f.read(pos - start)
        i = chunk.rfind(b"\n")
        if i >= 0:
            return start + i + 1
        pos = start
    return 0


class SegmentLedger:
    """``rows/<session>-<n>.jsonl`` segments on a file system that cannot append."""

    def __init__(self, location: Location) -> None:
        self.location = location
        self.session = f"{int(time.time()):010d}-{uuid.uuid4().hex[:8]}"
        self._buffer: list[bytes] = []
        self._seq = 0
        self._last = time.monotonic()

    def create(self) -> None:
        """Create the segment folder."""
        self.location.makedirs(SEGMENTS_DIR)

    def exists(self) -> bool:
        """Whether the ledger exists."""
        return self.location.exists(SEGMENTS_DIR)

    def segments(self) -> list[str]:
        """Segment names in write order."""
        return [n for n in self.location.list(SEGMENTS_DIR) if n.endswith(".jsonl")]

    def raw_lines(self) -> Iterator[tuple[int, bytes]]:
        """``(line number, bytes)`` of every line of every segment, then of the unflushed buffer."""
        n = 0
        for name in self.segments():
            for line in self.location.read_bytes(f"{SEGMENTS_DIR}/{name}").splitlines(keepends=True):
                n += 1
                if line.endswith(b"\n"):
                    yield n, line
        for line in list(self._buffer):
            n += 1
            yield n, line

    def append(self, line: bytes) -> None:
        """Buffer one line; write a segment every `SEGMENT_ROWS` lines or `SEGMENT_INTERVAL` s."""
        self._buffer.append(line)
        if len(self._buffer) >= SEGMENT_ROWS or time.monotonic() - self._last >= SEGMENT_INTERVAL:
            self.flush()

    def flush(self) -> None:
        """Write the buffered lines as one segment."""
        if self._buffer:
            self._seq += 1
            self.location.write_atomic(f"{SEGMENTS_DIR}/{self.session}-{self._seq:06d}.jsonl", b"".join(self._buffer))
            self._buffer.clear()
        self._last = time.monotonic()

    def rewrite(self, lines: list[bytes]) -> None:
        """Replace every segment by one holding ``lines``."""
        old = self.segments()
        self._buffer = list(lines)
        self.flush()
        mine = f"{self.session}-{self._seq:06d}.jsonl"
        for name in old:
            if name != mine:
                self.location.remove(f"{SEGMENTS_DIR}/{name}")

    def close(self) -> None:
        """Write what is buffered."""
        self.flush()


def open_ledger(location: Location) -> LocalLedger | SegmentLedger:
    """The ledger of ``location``: `LocalLedger` on a local file system (or where ``rows.jsonl``
    exists), else `SegmentLedger`."""
    if location.local:
        return LocalLedger(location)
    return SegmentLedger(location)


# -- the lock ------------------------------------------------------------------------------------------
_HELD_FDS: set[int] = set()


def _close_locks_in_child() -> None:
    """A forked child must not keep the parent's lock open (it would outlive the parent)."""
    for fd in list(_HELD_FDS):
        try:
            os.close(fd)
        except OSError:
            pass
    _HELD_FDS.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_locks_in_child)


#: Whether process ``pid`` exists on this machine (one definition: `cosim.extraction_folders`).
pid_alive = process_alive


class FolderLock:
    """Exclusive use of a results store by one campaign process (see the module docstring).

    Parameters
    ----------
    location : Location
    """

    def __init__(self, location: Location) -> None:
        self.location = location
        self._fd: int | None = None
        self._beat = 0.0
        self._remote = False

    def acquire(self) -> None:
        """Take the lock (a stale one is taken over).

        Raises
        ------
        ResultsStoreError
            Another live process holds it; the message names its PID.
        """
        if self.location.local:
            self._acquire_local()
        else:
            self._acquire_remote()

    def _acquire_local(self) -> None:
        path = self.location.path(LOCK_FILE)
        fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise ResultsStoreError(
                f"{self.location} is in use by another campaign process (PID {holder.get('pid', '?')}, since "
                f"{holder.get('since', '?')}); wait for it to finish or stop it, or use another --out") from None
        old = _read_holder(fd)
        if old.get("pid") not in (None, os.getpid()):
            logger.info("%s: taking over the stale lock of PID %s (no longer running)", self.location, old["pid"])
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(_holder()).encode(), 0)
        self._fd = fd
        _HELD_FDS.add(fd)

    def _acquire_remote(self) -> None:
        self._remote = True
        if self.location.exists(REMOTE_LOCK_FILE):
            try:
                old = json.loads(self.location.read_bytes(REMOTE_LOCK_FILE))
            except (ResultsStoreError, ValueError):
                old = {}
            same_host = old.get("host") == socket.gethostname()
            stale = ((same_host and not pid_alive(int(old.get("pid", 0) or 0)))
                     or time.time() - float(old.get("heartbeat", 0)) > REMOTE_LOCK_STALE)
            if not stale and not (same_host and old.get("pid") == os.getpid()):
                raise ResultsStoreError(
                    f"{self.location} is in use by another campaign process (PID {old.get('pid')} on "
                    f"{old.get('host')}, since {old.get('since')}); wait for it to finish, or delete "
                    f"{self.location.path(REMOTE_LOCK_FILE)} if that process is gone")
            logger.info("%s: taking over the stale lock of PID %s on %s", self.location, old.get("pid"),
                        old.get("host"))
        self.heartbeat(force=True)

    def heartbeat(self, force: bool = False) -> None:
        """Refresh a remote lock (at most every minute; a no-op locally)."""
        if not self._remote:
            return
        now = time.time()
        if force or now - self._beat >= _HEARTBEAT:
            self.location.write_atomic(REMOTE_LOCK_FILE, json.dumps(_holder()).encode())
            self._beat = now

    def release(self) -> None:
        """Give the lock back."""
        if self._fd is not None:
            _HELD_FDS.discard(self._fd)
            try:
                os.ftruncate(self._fd, 0)
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            finally:
                os.close(self._fd)
                self._fd = None
        if self._remote:
            self.location.remove(REMOTE_LOCK_FILE)
            self._remote = False


def _holder() -> dict[str, Any]:
    return {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%d %H:%M:%S"),
            "heartbeat": time.time()}


def _read_holder(fd: int) -> dict[str, Any]:
    try:
        raw = os.pread(fd, 4096, 0)
        return json.loads(raw) if raw.strip() else {}
    except (OSError, ValueError):
        return {}
