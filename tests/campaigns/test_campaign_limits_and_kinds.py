"""Edges a mutation pass of campaigns/ found unguarded (issue 17): the run limit at exactly its value,
the stale lock of a dead process on a URL store, and a run that kills its worker on every attempt
(also when isolated) being a ``model`` failure, not an ``infrastructure`` one redone on every resume.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import time
from typing import Any

import pytest

import campaigns.executors
import campaigns.run_one
from campaigns import CampaignSpec
from campaigns.errors import CampaignSpecError, ResultsStoreError
from campaigns.executors import LocalPoolExecutor
from campaigns.spec import run_limit
from campaigns.storage import REMOTE_LOCK_FILE, FolderLock, Location

BASE = {"robot": "1dof", "controller": "dalpha", "duration": 0.2}


@pytest.mark.parametrize("n, refused", [(10, False), (11, True)])
def test_the_run_limit_is_exact(n: int, refused: bool) -> None:
    spec = {"campaign": {"name": "lim"}, "base": BASE,
            "sample": {"method": "random", "n": n, "ranges": {"offset": [0.0, 0.01]}}}
    with run_limit(10):
        if refused:
            with pytest.raises(CampaignSpecError, match=r"11 runs .*more than the limit of 10\b"):
                CampaignSpec.from_dict(spec)
        else:
            assert CampaignSpec.from_dict(spec).count() == 10


def _dead_pid() -> int:
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    os.waitpid(pid, 0)
    return pid


@pytest.mark.parametrize("holder", ["dead", "alive"])
def test_a_url_stores_lock_of_a_dead_process_is_taken_over(holder: str) -> None:
    loc = Location(f"memory://flexlink-lock-{holder}-{os.getpid()}")
    pid = _dead_pid() if holder == "dead" else os.getppid()
    old = {"pid": pid, "host": socket.gethostname(), "since": "earlier", "heartbeat": time.time()}
    loc.write_atomic(REMOTE_LOCK_FILE, json.dumps(old).encode())
    lock = FolderLock(loc)
    if holder == "alive":      # a fresh heartbeat of a live process on this host: refused, naming it
        with pytest.raises(ResultsStoreError, match=rf"in use by another campaign process \(PID {pid} on"):
            lock.acquire()
        return
    lock.acquire()
    try:
        assert json.loads(loc.read_bytes(REMOTE_LOCK_FILE))["pid"] == os.getpid()
    finally:
        lock.release()


def _always_abort(task: dict[str, Any]) -> dict[str, Any]:
    os.abort()          # the run kills its process, isolated or not (not an FMU the isolation hosts)


def test_a_run_that_kills_every_process_it_runs_in_is_a_model_failure(monkeypatch) -> None:
    monkeypatch.setattr(campaigns.run_one, "execute_run", _always_abort)
    monkeypatch.setattr(campaigns.executors, "prepare_worker", lambda: None)
    rows: list[dict[str, Any]] = []
    task = {"run_id": "r0", "index": 0, "repeat": 0, "params": {"offset": 0.0}, "options": {"timeout": 30.0}}
    LocalPoolExecutor(workers=1, retries=1, start_method="fork").run([task], rows.append)
    assert len(rows) == 1
    row = rows[0]
    # a crash (SIGABRT), not a kill from outside: the run's own fault, not redone on resume
    assert row["status"] == "failed" and row["failure"] == "model", row
    assert row["attempts"] == 2 and "crashed its worker process" in row["error"]


def _killed_once(task: dict[str, Any]) -> dict[str, Any]:
    marker = task["params"]["marker"]
    if not os.path.exists(marker):
        open(marker, "w").close()
        os.kill(os.getpid(), signal.SIGKILL)       # killed from outside (the OOM killer, an operator)
    return {"run_id": task["run_id"], "index": task["index"], "repeat": task["repeat"], "status": "ok"}


@pytest.mark.parametrize("retries", [0, 1])
def test_a_run_whose_process_is_killed_once_is_run_again(monkeypatch, tmp_path, retries: int) -> None:
    """A kill from outside is not the run's fault: it is re-run at least once, even with retries = 0."""
    monkeypatch.setattr(campaigns.run_one, "execute_run", _killed_once)
    monkeypatch.setattr(campaigns.executors, "prepare_worker", lambda: None)
    rows: list[dict[str, Any]] = []
    task = {"run_id": "r0", "index": 0, "repeat": 0, "params": {"marker": str(tmp_path / "killed")},
            "options": {"timeout": 30.0}}
    LocalPoolExecutor(workers=1, retries=retries, start_method="fork").run([task], rows.append)
    assert [(r["status"], r["attempts"]) for r in rows] == [("ok", 2)], rows
