"""Executors: local pool vs a real Dask cluster give identical rows; a crashing FMU fails only its run,
and its row names the FMU, the FMI function and the time of the crash (the re-run is isolated)."""

from __future__ import annotations

import pytest

from campaigns import CampaignSpec, run_campaign
from campaigns.executors import DaskExecutor, LocalPoolExecutor
from campaigns.store import comparable

TWENTY = {
    "campaign": {"name": "twenty", "seed": 5, "repeats": 2},
    "base": {"robot": "2dof", "controller": "foc", "duration": 0.5, "move_start": 0.05, "move_duration": 0.25,
             "ss_window": 0.1},
    "grid": {"offset": [0.0, 0.003, 0.006, 0.009, 0.012], "noise_sigma": [0.0, 5e-4]},
}


def crash_campaign(retries: int) -> CampaignSpec:
    return CampaignSpec.from_dict({
        "campaign": {"name": "crash", "retries": retries, "system_hook": "tests.campaigns.crash_hook:add_crasher"},
        "base": {"robot": "2dof", "controller": "foc", "duration": 0.3, "move_start": 0.05, "move_duration": 0.2,
                 "ss_window": 0.1},
        "grid": {"offset": [0.0, 0.0123, 0.002, 0.004]},
    })


@pytest.fixture(scope="module")
def local_rows(tmp_path_factory):
    spec = CampaignSpec.from_dict(TWENTY)
    assert len(spec.runs()) == 20
    res = run_campaign(spec, tmp_path_factory.mktemp("local"), executor=LocalPoolExecutor(2))
    assert len(res.rows) == 20 and all(r["status"] == "ok" for r in res.rows)
    assert len({r["pid"] for r in res.rows}) == 2            # both workers were used
    return [comparable(r) for r in res.rows]


def test_repeat_runs_with_the_same_seeds_are_bit_identical(local_rows, tmp_path):
    again = run_campaign(CampaignSpec.from_dict(TWENTY), tmp_path, executor=LocalPoolExecutor(1))
    assert [comparable(r) for r in again.rows] == local_rows
    # the two repeats of a noisy point differ (derived seeds), the noise-free ones do not
    noisy = [r for r in local_rows if r["p.noise_sigma"] > 0 and r["p.offset"] == 0.003]
    assert noisy[0]["p.seed"] != noisy[1]["p.seed"] and noisy[0]["hf_q1_V"] != noisy[1]["hf_q1_V"]


def test_dask_preload_warms_every_worker_before_any_run(dask_cluster):
    from distributed import Client

    from campaigns.executors import worker_state

    with Client(dask_cluster, timeout=10) as c:
        state = c.run(worker_state)
    assert len(state) == 2 and all(v == {"preloaded": True, "blas_threads": 1} for v in state.values()), state


def test_dask_cluster_gives_identical_rows(local_rows, dask_cluster, tmp_path):
    res = run_campaign(CampaignSpec.from_dict(TWENTY), tmp_path, scheduler=dask_cluster)
    assert [r["executor"] for r in res.rows] == ["dask"] * 20
    assert [comparable(r) for r in res.rows] == local_rows


def test_crashing_fmu_fails_its_run_and_the_others_complete_local(crasher_fmu, tmp_path):
    res = run_campaign(crash_campaign(retries=1), tmp_path, executor=LocalPoolExecutor(2, retries=1))
    status = {r["p.offset"]: r for r in res.rows}
    assert len(res.rows) == 4
    bad = status[0.0123]
    assert bad["status"] == "failed" and bad["failure"] == "model" and bad["attempts"] == 2
    assert "FMU instance 'crasher' crashed the process (SIGABRT) in fmi2DoStep at t = 0.048 s" in bad["error"]
    assert all(status[o]["status"] == "ok" for o in (0.0, 0.002, 0.004))


def test_crashing_fmu_fails_its_run_and_the_others_complete_dask(crasher_fmu, dask_cluster, tmp_path):
    spec = crash_campaign(retries=1)
    res = run_campaign(spec, tmp_path, executor=DaskExecutor(dask_cluster, retries=1))
    status = {r["p.offset"]: r for r in res.rows}
    bad = status[0.0123]
    assert bad["status"] == "failed" and bad["failure"] == "model" and bad["attempts"] == 2
    assert "FMU instance 'crasher' crashed the process (SIGABRT) in fmi2DoStep" in bad["error"]
    assert all(status[o]["status"] == "ok" for o in (0.0, 0.002, 0.004))
    assert len({r["pid"] for r in res.rows if r["status"] == "ok"}) <= 2    # the Dask workers were not lost
