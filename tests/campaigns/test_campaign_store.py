"""Crash-safe, resumable results: torn lines, SIGKILL at random moments, resume = uninterrupted."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import tomli_w

from campaigns import CampaignSpec, ResultsStore
from campaigns.errors import ResultsStoreError
from campaigns.store import comparable

ROOT = Path(__file__).resolve().parents[2]

CAMPAIGN = {
    "campaign": {"name": "kill-test", "seed": 3},
    "base": {"robot": "2dof", "controller": "foc", "duration": 0.4, "noise_sigma": 5e-4, "move_start": 0.05,
             "move_duration": 0.2, "ss_window": 0.1},
    "grid": {"offset": [0.0, 0.002, 0.004, 0.006, 0.008, 0.01]},
}


def _spec() -> CampaignSpec:
    return CampaignSpec.from_dict(json.loads(json.dumps(CAMPAIGN)))


def test_torn_last_line_is_ignored_and_cut_before_the_next_append(tmp_path):
    store = ResultsStore(tmp_path, _spec())
    store.append({"run_id": "a", "index": 0, "status": "ok", "x": 1.0})
    with open(store.rows_path, "ab") as f:
        f.write(b'{"run_id": "b", "index": 1, "sta')          # killed mid-write
    assert [r["run_id"] for r in store.rows()] == ["a"]
    store.append({"run_id": "c", "index": 2, "status": "failed", "x": float("nan")})
    lines = store.rows_path.read_text().splitlines()
    assert len(lines) == 2 and all(json.loads(line) for line in lines)
    assert [r["run_id"] for r in store.rows()] == ["a", "c"]
    files = store.export()
    assert files["csv"].read_text().startswith("run_id,index")


def test_a_folder_of_another_campaign_is_refused(tmp_path):
    ResultsStore(tmp_path, _spec())
    other = _spec()
    other.base["duration"] = 0.5
    with pytest.raises(ResultsStoreError, match="another campaign"):
        ResultsStore(tmp_path, other)


def _run_cli(spec_file: Path, out: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "flexlink.cli", "campaign", "run", str(spec_file), "--out", str(out),
                             "--workers", "1"], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


def _table(out: Path) -> list[dict]:
    return [comparable(r) for r in ResultsStore(out).rows()]


def test_sigkill_at_random_moments_then_resume_equals_an_uninterrupted_run(tmp_path):
    spec_file = tmp_path / "kill.toml"
    spec_file.write_text(tomli_w.dumps(CAMPAIGN))
    ref_out = tmp_path / "ref"
    t0 = time.monotonic()
    assert _run_cli(spec_file, ref_out).wait(timeout=120) == 0
    full = time.monotonic() - t0
    reference = _table(ref_out)
    assert len(reference) == 6 and all(r["status"] == "ok" for r in reference)
    rng = random.Random(11)
    for trial, n_kills in enumerate((2, 1, 1)):
        out = tmp_path / f"trial{trial}"
        kills = 0
        for _ in range(n_kills):                            # kill at random moments
            proc = _run_cli(spec_file, out)
            time.sleep(rng.uniform(0.2, full))
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                kills += 1
            proc.wait(timeout=30)
            # whatever was left behind: the rows read back are complete, every series of a row loads
            store = ResultsStore(out) if (out / "rows.jsonl").exists() else None
            for row in store.rows() if store else []:
                assert row["series_bytes"] > 0 and store.load_series(row["run_id"]).time.size > 0
        assert _run_cli(spec_file, out).wait(timeout=120) == 0      # resume to the end
        table = _table(out)
        assert table == reference, f"trial {trial} ({kills} kills) differs from the uninterrupted run"
        lines = [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]
        assert len({row["run_id"] for row in lines}) == len(lines) == 6      # nothing duplicated
    import pyarrow.parquet as pq

    assert pq.read_table(ref_out / "results.parquet").num_rows == 6
