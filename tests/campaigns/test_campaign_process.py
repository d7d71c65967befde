"""``controller_process = true``: the law runs in its own process behind the lock-step link."""

from __future__ import annotations

import pytest

from campaigns import CampaignSpec, CampaignSpecError, run_campaign
from campaigns.executors import InlineExecutor
from campaigns.store import comparable

U_HAT = {"rms_u_hat1", "rms_u_hat2", "hf_u_hat1", "hf_u_hat2"}


def campaign(process: bool, **base) -> CampaignSpec:
    return CampaignSpec.from_dict({
        "campaign": {"name": "proc", "controller_process": process},
        "base": {"robot": "2dof", "duration": 2.5, "noise_sigma": 5e-4, **base},
        "grid": {"controller": ["foc", "pd65"], "offset": [0.01]},
    })


def test_controller_process_gives_the_in_process_rows(tmp_path):
    pytest.importorskip("hil.lockstep")
    local = run_campaign(campaign(False), tmp_path / "a", executor=InlineExecutor()).rows
    linked = run_campaign(campaign(True), tmp_path / "b", executor=InlineExecutor()).rows
    assert [r["status"] for r in linked] == ["ok", "ok"]
    for a, b in zip(local, linked):
        a = {k: v for k, v in comparable(a).items() if k not in U_HAT}
        assert {k: v for k, v in comparable(b).items() if k not in U_HAT} == a   # doubles cross bit for bit
        assert not U_HAT & set(b)                    # the link carries no law-internal signals


def test_controller_process_refuses_a_custom_trajectory():
    with pytest.raises(CampaignSpecError, match="default trajectory; remove move_duration"):
        campaign(True, move_duration=0.5)
