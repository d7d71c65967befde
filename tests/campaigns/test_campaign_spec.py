"""Campaign files: validation before any run, sweep expansion, seeds, run ids."""

from __future__ import annotations

import math

import numpy as np
import pytest

from campaigns import CampaignSpec, CampaignSpecError
from campaigns.library import builtin_names, load_campaign
from campaigns.parameters import PARAMETERS, build_setup
from campaigns.spec import derive_seed, run_id

BASE = {"robot": "2dof", "controller": "foc", "duration": 2.0}


def spec(**tables):
    data = {"campaign": {"name": "t"}, "base": dict(BASE)}
    data.update(tables)
    return CampaignSpec.from_dict(data)


def test_typo_in_a_parameter_is_refused_with_a_suggestion():
    with pytest.raises(CampaignSpecError, match=r"unknown parameter 'ofset'.*did you mean 'offset'"):
        spec(grid={"ofset": [0.0, 0.01]})
    with pytest.raises(CampaignSpecError, match=r"'noise_sigam'.*did you mean 'noise_sigma'"):
        CampaignSpec.from_dict({"campaign": {"name": "t"}, "base": {**BASE, "noise_sigam": 1e-3}})
    with pytest.raises(CampaignSpecError, match=r"unknown table \[gird\].*did you mean 'grid'"):
        CampaignSpec.from_dict({"campaign": {"name": "t"}, "base": BASE, "gird": {}})


def test_out_of_range_values_name_the_key_and_the_range():
    with pytest.raises(CampaignSpecError, match=r"'m_t'.*= -0.01.*\[0.0001, 1\] kg"):
        spec(grid={"m_t": [0.01, -0.01]})
    with pytest.raises(CampaignSpecError, match=r"'phi2_star'.*Remark 1"):
        spec(grid={"phi2_star": [1.5]})
    with pytest.raises(CampaignSpecError, match=r"'controller' = 'dalpha' is not a 2dof law"):
        spec(grid={"controller": ["foc", "dalpha"]})
    with pytest.raises(CampaignSpecError, match=r"applies to the 1dof robot"):
        spec(grid={"env_K": [1.0]})
    with pytest.raises(CampaignSpecError, match=r"'p'.*\[-1000, -1\]"):
        spec(grid={"p": [-60.0, 10.0]})


def test_law_overrides_are_checked_by_building_the_law_before_any_run():
    with pytest.raises(CampaignSpecError, match=r"cannot be built.*phi_mdeg"):
        spec(grid={"law.phi_mdeg": [60.0]})
    s = spec(grid={"law.phi_m_deg": [60.0, 70.0]})
    assert [r.params["law.phi_m_deg"] for r in s.runs()] == [60.0, 70.0]


def test_grid_times_sample_times_repeats():
    s = spec(grid={"offset": [0.0, 0.01], "controller": ["foc", "pd65"]},
             sample={"method": "lhs", "n": 3, "ranges": {"noise_sigma": [0.0, 1e-3]}})
    s.repeats = 2
    runs = s.runs()
    assert len(runs) == 2 * 2 * 3 * 2
    assert len({r.run_id for r in runs}) == len(runs)
    assert {r.params["controller"] for r in runs} == {"foc", "pd65"}
    # repeats get derived seeds, identical across points (common random numbers)
    assert {r.params["seed"] for r in runs if r.repeat == 0} == {derive_seed(1, 0)}
    assert derive_seed(1, 0) != derive_seed(1, 1) != derive_seed(2, 1)


def test_latin_hypercube_puts_one_point_in_every_stratum():
    s = spec(sample={"method": "lhs", "n": 10, "ranges": {"offset": [0.0, 0.01], "m_t": [0.005, 0.015]}})
    pts = s.sample_points()
    for key, (lo, hi) in (("offset", (0.0, 0.01)), ("m_t", (0.005, 0.015))):
        strata = sorted(int((p[key] - lo) / (hi - lo) * 10) for p in pts)
        assert strata == list(range(10))
    assert pts == s.sample_points()                      # reproducible from the master seed
    other = spec(sample={"method": "lhs", "n": 10, "ranges": {"offset": [0.0, 0.01], "m_t": [0.005, 0.015]}})
    other.seed = 2
    assert other.sample_points() != pts


def test_random_sampling_stays_in_range():
    s = CampaignSpec.from_dict({"campaign": {"name": "t"}, "base": {**BASE, "ramp_duration": 2.0},
                                "sample": {"method": "random", "n": 50, "ranges": {"ramp_slope": [0.0, 0.01]}}})
    vals = np.array([p["ramp_slope"] for p in s.sample_points()])
    assert vals.min() >= 0.0 and vals.max() <= 0.01 and vals.std() > 0.001
    with pytest.raises(CampaignSpecError, match=r"method = 'sobol'"):
        spec(sample={"method": "sobol", "n": 5, "ranges": {"offset": [0, 0.01]}})
    with pytest.raises(CampaignSpecError, match=r"low < high"):
        spec(sample={"n": 5, "ranges": {"offset": [0.01, 0.0]}})


def test_run_id_is_a_stable_hash_of_the_parameters():
    assert run_id({"a": 1.0, "b": "x"}, 0) == run_id({"b": "x", "a": 1.0}, 0)
    assert run_id({"a": 1.0}, 0) != run_id({"a": 1.0 + 1e-15}, 0)
    assert run_id({"a": 1.0}, 0) != run_id({"a": 1.0}, 1)
    assert [r.run_id for r in spec(grid={"offset": [0.0, 0.01]}).runs()] == \
           [r.run_id for r in spec(grid={"offset": [0.0, 0.01]}).runs()]


def test_parameters_map_onto_start_values_and_law_overrides():
    s = build_setup({"robot": "2dof", "controller": "pd65", "offset": 0.0034, "ramp_slope": 0.00693,
                     "ramp_start": 4.0, "ramp_duration": 6.0, "noise_sigma": 5e-4, "noise_bandwidth": 100.0,
                     "m_t": 0.012, "kappa": 0.6, "friction": 1.0, "p": -40.0, "phi2_star": 0.3, "seed": 5,
                     "law.phi_m_deg": 65.0})
    st = s.starts
    assert st["sg1.offset"] == 0.0034 and st["sg1.disturbance_unit"] == 1
    assert st["sg1.ramp_end"] == pytest.approx(0.0034 + 0.00693 * 6.0) and st["sg1.ramp_enabled"] is True
    assert st["sg1.noise_type"] == 2 and st["sg1.noise_cutoff"] == 100.0 and st["sg1.seed"] == 5
    assert st["plant.m_t"] == 0.012 and st["plant.kappa"] == 0.6
    assert st["plant.Gamma_nlc1"] == pytest.approx(0.144) and st["plant.Gamma_nlc2"] == pytest.approx(0.126)
    assert s.law == {"p": -40.0, "phi_m_deg": 65.0}
    assert s.trajectory["target2"] == 0.3 and s.ramp == (4.0, 10.0)
    one = build_setup({"robot": "1dof", "env_K": 5.0, "env_v": 0.1, "m_t": 0.02, "kappa": 0.7, "env_table": "table3"})
    assert one.starts["plant.K_env"] == 5.0 and one.starts["plant.m"] == 0.02 and one.starts["plant.c"] == 0.7
    assert one.starts["plant.impedance_table"].startswith("0.067 6.6 0.16")
    with pytest.raises(CampaignSpecError, match="either 'ramp_slope' or 'ramp_end'"):
        build_setup({"robot": "2dof", "ramp_slope": 0.01, "ramp_end": 0.05, "ramp_duration": 1.0})


def test_recorded_disturbance_file_must_exist(tmp_path):
    with pytest.raises(CampaignSpecError, match="disturbance_file.*existing CSV"):
        spec(grid={"disturbance_file": [str(tmp_path / "missing.csv")]})
    f = tmp_path / "d.csv"
    f.write_text("time,value\n0,0\n1,0.01\n")
    s = build_setup({"robot": "2dof", "disturbance_file": str(f), "disturbance_scale": 2.0})
    assert s.starts["sg1.playback_file"] == str(f.resolve()) and s.starts["sg1.playback_scale"] == 2.0


def test_every_registry_parameter_documents_its_range():
    for p in PARAMETERS.values():
        text = p.allowed()
        assert text and (p.kind not in ("float", "int") or (p.lo is not None and p.hi is not None)), p.name
        assert p.description


def test_builtin_campaigns_load_full_and_reduced():
    names = builtin_names()
    assert {"paper1-fig7", "paper1-fig10", "paper1-fig11", "paper1-experiment", "paper2-force",
            "robustness-map"} <= set(names)
    full = load_campaign("robustness-map")
    red = load_campaign("robustness-map", reduced=True)
    assert len(full.runs()) == 7 * 4 * 4 * 3 and len(red.runs()) < len(full.runs())
    with pytest.raises(CampaignSpecError, match=r"did you mean 'paper1-fig7'"):
        load_campaign("paper1-fig8")
    assert math.isclose(load_campaign("paper1-fig10").base["ramp_end"], 0.045)


def test_law_overrides_can_be_sampled():
    s = spec(sample={"method": "random", "n": 3, "ranges": {"law.phi_m_deg": [60.0, 70.0]}})
    vals = [r.params["law.phi_m_deg"] for r in s.runs()]
    assert len(vals) == 3 and all(60.0 <= v <= 70.0 for v in vals)
    with pytest.raises(CampaignSpecError, match="two numbers"):
        spec(sample={"n": 3, "ranges": {"law.realisation": ["a", "b"]}})


def test_a_disturbance_on_both_gauges_has_independent_noise():
    s = build_setup({"robot": "2dof", "disturbance_gauge": "both", "offset": 0.0034, "noise_sigma": 5e-4,
                     "seed": 5})
    st = s.starts
    for g in ("sg1", "sg2"):
        assert st[f"{g}.offset"] == 0.0034 and st[f"{g}.noise_sigma"] == 5e-4 and st[f"{g}.noise_type"] == 1
    assert st["sg1.seed"] == 5 and st["sg2.seed"] not in (5, 0)
    assert build_setup({"robot": "2dof", "disturbance_gauge": "sg2", "offset": 0.001, "noise_sigma": 1e-4,
                        "seed": 5}).starts["sg2.seed"] == 5
    with pytest.raises(CampaignSpecError, match="disturbance_gauge.*'both'"):
        build_setup({"robot": "2dof", "disturbance_gauge": "all", "offset": 0.001})
