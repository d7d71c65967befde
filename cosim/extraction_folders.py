"""The temporary folders a master extracts its FMUs into, and the clean-up of stale ones.

Each `cosim.master.Master` extracts into ``<tmp>/flexlink-cosim-<pid>-XXXX`` and removes it when
closed. A master whose process died (SIGKILL, a crash in an FMU) cannot; the next master of any
process removes the folders whose process no longer exists.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from pathlib import Path

logger = logging.getLogger(__name__)

#: Extraction folders are named <prefix><pid>-...: a folder whose process is gone is stale.
PREFIX = "flexlink-cosim-"


def new_extraction_folder() -> Path:
    """A new, empty extraction folder of this process."""
    return Path(tempfile.mkdtemp(prefix=f"{PREFIX}{os.getpid()}-"))


def _zombie(pid: int) -> bool:
    """Whether ``pid`` is a zombie (dead, waiting to be reaped); False where ``/proc`` is absent."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    # "pid (comm) S ...": comm may hold spaces and parentheses, the state follows the last ')'.
    return stat[stat.rfind(")") + 2:][:1] in ("Z", "X")


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (a live process of another user counts).

    A zombie does not run: a process killed after its parent died is re-parented to PID 1, and in
    a container whose PID 1 does not reap, it stays a zombie for ever; its folders, sockets and
    locks are stale all the same.
    """
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return not _zombie(pid)
    return not _zombie(pid)


def remove_stale_extraction_folders() -> None:
    """Delete extraction folders left by masters whose process died (SIGKILL, crash)."""
    root = Path(tempfile.gettempdir())
    for folder in root.glob(f"{PREFIX}*"):
        pid_text = folder.name[len(PREFIX):].split("-", 1)[0]
        if not pid_text.isdigit() or int(pid_text) == os.getpid():
            continue
        if not process_alive(int(pid_text)):
            shutil.rmtree(folder, ignore_errors=True)
            logger.debug("removed the stale extraction folder %s", folder)


__all__ = ["PREFIX", "new_extraction_folder", "process_alive", "remove_stale_extraction_folders"]
