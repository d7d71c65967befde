"""Resume does exactly the runs that are not finished, whatever order and status the ledger holds.

Issue 17: two regressions passed the whole suite because resume was exercised only by a one-worker
kill whose runs finish in order and are all ``ok``: ``finished_ids`` keeping only ``ok`` rows (failed
and diverged runs redone: duplicate rows) and resume skipping the first N runs instead of the N
finished ones. Here the ledger is written out of order with every status a finished run can have,
and the test checks which runs the executor is asked for.
"""

from __future__ import annotations

import json
from typing import Any

from campaigns import CampaignSpec, ResultsStore
from campaigns.executors import InlineExecutor
from campaigns.runner import run_campaign
from campaigns.store import comparable

CAMPAIGN = {
    "campaign": {"name": "resume-order", "seed": 5},
    "base": {"robot": "2dof", "controller": "foc", "duration": 0.3, "noise_sigma": 5e-4, "move_start": 0.05,
             "move_duration": 0.15, "ss_window": 0.1},
    "grid": {"offset": [0.0, 0.002, 0.004, 0.006, 0.008, 0.01]},
}


class RecordingExecutor:
    """Runs tasks in this process and records the run ids it was given, in order."""

    def __init__(self) -> None:
        self.inner = InlineExecutor()
        self.asked: list[str] = []

    def run(self, tasks: Any, on_row: Any) -> None:
        tasks = list(tasks)
        self.asked = [t["run_id"] for t in tasks]
        self.inner.run(tasks, on_row)


def _spec() -> CampaignSpec:
    return CampaignSpec.from_dict(json.loads(json.dumps(CAMPAIGN)))


def test_resume_runs_exactly_the_unfinished_runs_from_an_out_of_order_ledger(tmp_path) -> None:
    spec = _spec()
    full = RecordingExecutor()
    run_campaign(spec, tmp_path / "full", executor=full, summarise=False)
    ids = [r.run_id for r in spec.iter_runs()]
    assert full.asked == ids and len(ids) == 6
    with ResultsStore(tmp_path / "full") as store:
        reference = {r["run_id"]: r for r in store.rows()}
    assert all(reference[i]["status"] == "ok" for i in ids)

    # the ledger a crashed campaign could leave: finished out of order, every finished status
    status = {ids[0]: ("diverged", ""), ids[1]: ("ok", ""), ids[2]: ("failed", "model"),
              ids[3]: ("failed", "infrastructure"), ids[4]: ("ok", ""), ids[5]: ("ok", "")}
    order = [ids[5], ids[1], ids[4], ids[0], ids[2], ids[3]]
    store = ResultsStore(tmp_path / "resumed", spec)
    for rid in order:
        row = dict(reference[rid], status=status[rid][0])
        if status[rid][1]:
            row["failure"] = status[rid][1]
        store.append(row)
    store.close()

    again = RecordingExecutor()
    result = run_campaign(spec, tmp_path / "resumed", executor=again, summarise=False)
    # only the infrastructure failure is redone: not the diverged or model-failed runs, and not
    # "the first N" (N = 5 finished lines would skip ids[0..4] and run ids[5])
    assert again.asked == [ids[3]]
    assert result.skipped == 5
    with ResultsStore(tmp_path / "resumed") as store:
        rows = store.rows()
        assert [r["run_id"] for r in rows] == ids                 # one row per run, campaign order
        assert len(store.lines()) == 7                            # 6 copied lines + the one redone run
    redone = next(r for r in rows if r["run_id"] == ids[3])
    assert redone["status"] == "ok" and comparable(redone) == comparable(reference[ids[3]])

    # --retry-failed also redoes the model failure, still not the diverged run
    third = RecordingExecutor()
    run_campaign(spec, tmp_path / "resumed", executor=third, summarise=False, retry_failed=True)
    assert third.asked == [ids[2]]
    # nothing left: a further resume asks for no run
    fourth = RecordingExecutor()
    run_campaign(spec, tmp_path / "resumed", executor=fourth, summarise=False)
    assert fourth.asked == []
