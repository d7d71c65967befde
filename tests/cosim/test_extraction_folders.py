"""Stale extraction folders: which processes count as gone (dead, zombie) and which folders stay."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from cosim.extraction_folders import PREFIX, process_alive, remove_stale_extraction_folders


def _folder(pid: int | str) -> Path:
    return Path(tempfile.mkdtemp(prefix=f"{PREFIX}{pid}-"))


def _zombie() -> int:
    """A child that has exited and is not reaped yet (the state of an orphan under a non-reaping PID 1)."""
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    deadline = time.monotonic() + 10
    while Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
        assert time.monotonic() < deadline, "the forked child did not exit"
        time.sleep(0.01)
    return pid


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_a_zombie_is_not_alive_and_its_folder_is_removed():
    pid = _zombie()
    try:
        os.kill(pid, 0)                                   # the kernel still knows the pid ...
        assert not process_alive(pid)                     # ... but it runs no more
        folder = _folder(pid)
        remove_stale_extraction_folders()
        assert not folder.exists()
    finally:
        os.waitpid(pid, 0)


def test_folders_of_live_processes_and_of_this_one_stay_those_of_dead_ones_go():
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()                                            # reaped: the pid no longer exists
    folders = {"live": _folder(live.pid), "own": _folder(os.getpid()), "dead": _folder(dead.pid),
               "odd": _folder("notapid")}
    try:
        assert process_alive(live.pid) and process_alive(os.getpid()) and not process_alive(dead.pid)
        remove_stale_extraction_folders()
        assert {k: f.exists() for k, f in folders.items()} == {"live": True, "own": True, "dead": False,
                                                                "odd": True}
    finally:
        live.kill()
        live.wait()
        for f in folders.values():
            if f.exists():
                f.rmdir()
