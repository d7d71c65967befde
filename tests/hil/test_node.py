"""What the link's processes share (`hil.node`): the atomic report file and the removal of files
left by killed processes (issue 14), each with a real process killed by SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from hil.lockstep import child_env
from hil.node import remove_stale_sockets


_WRITER = """
import json, sys
from hil.node import write_text_atomic
path = sys.argv[1]
n = 0
while True:
    n += 1
    write_text_atomic(path, json.dumps({"n": n, "pad": "x" * 200000}))
"""


def test_link_report_write_is_atomic_under_sigkill(tmp_path: Path) -> None:
    """A writer of the rig's link.json (`hil.node.write_text_atomic`) SIGKILLed at random moments:
    the file is always absent or complete JSON, and the next write removes the dead writer's
    temporary file (issue 14: 0-byte / truncated link.json)."""
    import random

    from hil.node import write_text_atomic

    target = tmp_path / "link.json"
    rnd = random.Random(14)
    for i in range(4):
        p = subprocess.Popen([sys.executable, "-c", _WRITER, str(target)], env=child_env())
        if i == 0:  # the first writer gets to write at least once
            deadline = time.monotonic() + 20.0
            while not target.exists() and time.monotonic() < deadline:
                time.sleep(0.01)
        time.sleep(0.1 + rnd.random() * 0.2)
        p.kill()
        p.wait()
        if target.exists():
            data = json.loads(target.read_text())  # never truncated
            assert data["n"] >= 1 and len(data["pad"]) == 200000
    assert target.exists()
    write_text_atomic(target, "{}")
    assert json.loads(target.read_text()) == {}
    assert not list(tmp_path.glob(".link.json.tmp-*"))


_BINDER = """
import socket, sys, time
s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
s.bind(sys.argv[1])
s.listen(1)
print("bound", flush=True)
time.sleep(60)
"""


def test_stale_lockstep_sockets_of_killed_processes_are_removed(tmp_path: Path) -> None:
    """A controller killed with SIGKILL cannot unlink its ``flexlink-*.sock``; the next start removes
    it (`remove_stale_sockets`), never a socket a live process still has bound, nor other files."""
    dead, live = tmp_path / "flexlink-dead.sock", tmp_path / "flexlink-live.sock"
    procs = []
    for path in (dead, live):
        p = subprocess.Popen([sys.executable, "-c", _BINDER, str(path)], stdout=subprocess.PIPE, text=True)
        assert p.stdout.readline().strip() == "bound"
        procs.append(p)
    other = tmp_path / "flexlink-notes.sock.txt"
    other.write_text("not a socket")
    try:
        os.kill(procs[0].pid, signal.SIGKILL)
        procs[0].wait()
        assert dead.exists()  # left behind
        removed = remove_stale_sockets(tmp_path)
        assert removed == [dead.resolve()]
        assert not dead.exists() and live.exists() and other.exists()
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as c:
            c.connect(str(live))  # the live one still works
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait()
