"""The local pool's submit race (issue 17), reproduced deterministically on the supervised run processes.

A run process dies *after* its run has finished and been handed to ``on_row``: whether it had
already taken its next run (the supervisor starts the next runs before storing the finished ones;
that run is then re-run, a lost process costs one attempt) or not (not charged at all: a runner
answers for a run only once it has acknowledged it), every run completes exactly once, another
process replaces the dead one and the campaign goes on at full width -- even with ``retries = 0``.
The test kills the process from inside ``on_row`` and waits until it is gone, so the window is hit
on every run.
"""

from __future__ import annotations

import os
import signal
import time
from typing import Any

import pytest

import campaigns.executors
import campaigns.run_one
from campaigns.executors import LocalPoolExecutor


def _fake_run(task: dict[str, Any]) -> dict[str, Any]:
    time.sleep(0.05)   # keep the other runner's run in flight while the first one is harvested
    return {"run_id": task["run_id"], "index": task["index"], "repeat": task["repeat"],
            "status": "ok", "pid": os.getpid()}


def _tasks(n: int) -> list[dict[str, Any]]:
    return [{"run_id": i, "index": i, "repeat": 0, "params": {"offset": 0.0}} for i in range(n)]


@pytest.fixture
def fake_runs(monkeypatch):
    """Forked run processes inherit the patched run (no FMUs, no imports to wait for)."""
    monkeypatch.setattr(campaigns.run_one, "execute_run", _fake_run)
    monkeypatch.setattr(campaigns.executors, "prepare_worker", lambda: None)


def _wait_gone(pid: int, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().split(")")[-1].split()[0] == "Z":   # dead, not yet reaped by the supervisor
                    return
        except FileNotFoundError:
            return
        if time.monotonic() > deadline:
            raise AssertionError(f"process {pid} did not die within {timeout} s")
        time.sleep(0.005)


def test_worker_killed_between_a_finished_runs_callback_and_the_next_submit(fake_runs):
    rows: list[dict[str, Any]] = []
    killed: list[int] = []

    def on_row(row: dict[str, Any]) -> None:
        rows.append(row)
        if not killed:
            killed.append(row["pid"])
            os.kill(row["pid"], signal.SIGKILL)    # the process whose run just finished
            _wait_gone(row["pid"])                 # ... dead before the supervisor sends it the next run

    LocalPoolExecutor(workers=2, retries=0).run(_tasks(6), on_row)

    assert killed, "no row was delivered"
    assert sorted(r["run_id"] for r in rows) == list(range(6))   # every run exactly once
    assert all(r["status"] == "ok" for r in rows), [r for r in rows if r["status"] != "ok"]
    assert killed[0] not in {r["pid"] for r in rows[1:]}         # the dead process was replaced


def test_runs_after_the_race_still_use_a_full_pool(fake_runs):
    """After the replacement the remaining runs go to two processes, not one."""
    rows: list[dict[str, Any]] = []

    def on_row(row: dict[str, Any]) -> None:
        rows.append(row)
        if len(rows) == 1:
            os.kill(row["pid"], signal.SIGKILL)
            _wait_gone(row["pid"])

    LocalPoolExecutor(workers=2, retries=0).run(_tasks(8), on_row)
    assert sorted(r["run_id"] for r in rows) == list(range(8))
    assert len({r["pid"] for r in rows[2:]}) == 2
