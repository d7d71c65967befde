"""Issue 13's campaign pieces on synthetic data: the hold-window vibration metrics, the ramp on one
gauge, list-valued law overrides, ``foc-dz`` as a campaign controller, the summary's thresholds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from campaigns.errors import CampaignSpecError
from campaigns.metrics import hold_times, hold_vibration
from campaigns.parameters import build_setup, check_value
from campaigns.summaries import NEGLIGIBLE_MM, Statement, mm_phi1, render
from campaigns.summaries_extra import paper1_long_hold, pd65_final_value
from campaigns.verdicts import design_verdicts, law_key


def test_hold_vibration_reads_the_windows_30_s_and_120_s_after_the_move() -> None:
    t = np.arange(0.0, 122.0 + 1e-9, 0.002)
    amp = np.where(t < 40.0, 1e-3, 4e-3)             # the vibration grows 4x between the windows
    x = amp * np.sin(2 * math.pi * 2.3 * t) + 1e-4 * t  # plus a drift the straight-line fit removes
    early, late, growth = hold_vibration(t, x, 2.0, 1.5)
    assert early == pytest.approx(1e-3, rel=0.02) and late == pytest.approx(4e-3, rel=0.02)
    assert growth == pytest.approx(4.0, rel=0.03)
    assert hold_times(2.0, 122.0) == (30.0, 120.0)
    assert hold_times(2.0, 42.0) == (10.0, 40.0)      # a short hold: a quarter of it and its end
    e, l_, g = hold_vibration(t[t <= 3.0], x[t <= 3.0], 2.0, 1.5)
    assert math.isnan(e) or math.isnan(g)


def test_ramp_on_one_gauge_and_list_law_values() -> None:
    s = build_setup({"robot": "2dof", "controller": "foc-dz", "disturbance_gauge": "both", "ramp_gauge": "sg1",
                     "offset": 0.0034, "noise_sigma": 5e-4, "ramp_start": 4.0, "ramp_duration": 6.0,
                     "ramp_end": 0.045, "law.realisation_band": [0.1, 3000.0]})
    assert s.starts["sg1.ramp_enabled"] is True and "sg2.ramp_enabled" not in s.starts
    assert s.starts["sg2.offset"] == 0.0034 and s.starts["sg2.noise_sigma"] == 5e-4
    assert s.law == {"realisation_band": [0.1, 3000.0]}
    with pytest.raises(CampaignSpecError, match="ramp_gauge"):
        build_setup({"robot": "2dof", "disturbance_gauge": "sg2", "ramp_gauge": "sg1", "offset": 0.01,
                     "ramp_slope": 0.001, "ramp_duration": 1.0})
    with pytest.raises(CampaignSpecError, match="list of numbers"):
        check_value("law.realisation_band", ["a", 1], "2dof")
    assert law_key({"realisation_band": [0.1, 3000.0]}) == (("realisation_band", (0.1, 3000.0)),)
    v = design_verdicts(s)                            # list-valued overrides can key the verdict caches
    assert v["xi_stable"] is True


def test_long_hold_statements_and_their_thresholds() -> None:
    def row(ctrl: str, early: float, late: float, ramp: float) -> dict:
        return {"p.controller": ctrl, "status": "ok", "diverged": False, "hold_early_s": 30.0, "hold_late_s": 120.0,
                "hold_vibration_early_rad": early, "hold_vibration_late_rad": late,
                "hold_vibration_growth": late / early, "ramp_error_rad": ramp}

    rows = [row("foc", 1e-3, 1e-2, 1.4e-3), row("foc-dz", 4e-4, 4.4e-4, 1.3e-3), row("ioc59", 7e-4, 1e-3, 1.5e-3)]
    st = paper1_long_hold(rows)
    assert [s.holds for s in st[:3]] == [True, True, True]
    assert "1.2x" in st[0].threshold and "issue 13" in st[0].threshold
    rows[1] = row("foc-dz", 4e-4, 5e-4, 1.3e-3)       # 1.25x: not bounded by issue 13's criterion
    assert paper1_long_hold(rows)[0].holds is False
    rows[1] = row("foc-dz", 4e-4, 4.4e-4, 1.6e-3)     # worse than (59) over the ramp
    assert paper1_long_hold(rows)[2].holds is False


def test_render_prints_the_threshold_and_does_not_hold() -> None:
    text = render("x", [Statement("c", "m 1.0", "p", False, "t (Sec. VI-G)"), Statement("i", "m", "-", None)])
    assert "[DOES NOT HOLD] c" in text and "threshold: t (Sec. VI-G)" in text and "0 of 1 statements hold" in text


def test_paper_derived_numbers() -> None:
    # 0.2 mm at the tip (Sec. VI-G) as an azimuth error at phi2* = pi/8
    assert mm_phi1(NEGLIGIBLE_MM / (505.0 * math.cos(math.pi / 8))) == pytest.approx(NEGLIGIBLE_MM)
    e, _ = pd65_final_value(0.0034)                   # final-value theorem on (60) for PD (65)
    from controller.registry import outer_design

    d = outer_design("pd65", math.pi / 8)
    assert e == pytest.approx(abs(0.0034 * d.params["Kp"] / (d.params["Kp"] + d.w2)))


def test_campaign_parameters_carry_band_and_order_to_the_law() -> None:
    from campaigns.run_one import make_run_law
    from campaigns.spec import CampaignSpec

    spec = CampaignSpec.from_dict({
        "campaign": {"name": "bands"},
        "base": {"robot": "2dof", "controller": "foc", "duration": 1.0, "law.realisation": "oustaloup"},
        "grid": {"law.realisation_band": [[1.0, 300.0], [0.1, 3000.0]], "law.realisation_order": [7, 9]},
    })
    runs = spec.runs()
    assert len(runs) == 4
    states = {(tuple(r.params["law.realisation_band"]), r.params["law.realisation_order"]):
              make_run_law(build_setup(r.params)).realisations[0].n for r in runs}
    assert states[((1.0, 300.0), 9)] == states[((1.0, 300.0), 7)] + 2
    with pytest.raises(CampaignSpecError, match="odd order"):
        CampaignSpec.from_dict({"campaign": {"name": "bad"}, "base": {
            "robot": "2dof", "controller": "foc", "law.realisation": "oustaloup", "law.realisation_order": 8}})
