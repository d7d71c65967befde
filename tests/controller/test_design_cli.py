"""``flexlink design``: text, JSON, plots and one-line errors."""

from __future__ import annotations

import json
import logging

import pytest

from flexlink.cli import main


def test_foc_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["design", "foc", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["design"]["params"]["alpha"] == pytest.approx(1.4388, abs=1e-3)
    assert out["margins_ideal"]["phi_m_deg"] == pytest.approx(70.0, abs=1e-6)
    assert out["margins_ideal_without_fast_dynamics"]["phase_margin_at_design_w_c_deg"] == pytest.approx(106.87, abs=0.01)
    assert out["sensitivity_slope_db_per_decade_ideal"] == pytest.approx(28.8, rel=0.01)
    assert out["xi"]["stable"] is True


def test_text_output_and_plots(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["design", "ioc59", "--plot", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "sigma" in text and "max_real_part" in text
    assert {p.name for p in tmp_path.iterdir()} == {"ioc59_bode.png", "ioc59_nyquist.png", "ioc59_sensitivity.png"}


def test_force_and_inner(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["design", "pd", "--no-region", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["design"]["exists"] is False and out["free_motion_stable"] is False
    assert main(["design", "inner-loop", "--inertia", "1.85e-3", "--viscous", "28.5e-3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["design"]["h"] == pytest.approx(224.6, rel=1e-3)


def test_spec_error_is_one_line(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.ERROR):
        assert main(["design", "foc", "--wc", "10"]) == 1
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "choose w_c >" in errors[0].getMessage() and errors[0].exc_info is None


def test_band_and_order_and_discretisation_report(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["design", "foc", "--realisation", "oustaloup", "--band", "0.1", "3000", "--order", "9",
                 "--sample-time", "0.001", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["design"]["realisation_band"] == [0.1, 3000.0] and out["design"]["realisation_order"] == 9
    disc = out["discretisation"]
    assert disc["sample_time"] == 0.001 and disc["accepted"] is True and disc["refusal"] == ""
    assert disc["band"][1] == pytest.approx(0.8 * 3.141592653589793 / 0.001)
    assert disc["dc_gain_continuous"] == 0.0 and disc["dc_gain_discrete"] == 0.0
    # issue 13: the bounds hold over the whole reported band, 0.01 rad/s to 0.8 x Nyquist
    assert disc["max_magnitude_error_db"] <= disc["bounds"]["magnitude_db"] == 0.5
    assert disc["max_phase_error_deg"] <= disc["bounds"]["phase_deg"] == 3.0
    assert disc["method"] == "tustin-corrected" and disc["prewarp"] is None


def test_inner_loop_dead_zone_auto_json(capsys: pytest.CaptureFixture[str]) -> None:
    from controller.registry import remedy

    assert main(["design", "inner-loop", "--dead-zone", "auto", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)["friction_remedy"]
    designs = remedy("foc")
    for key, d in zip(("motor1", "motor2"), designs):
        m = out[key]
        assert m["dead_zone"] == pytest.approx(d.dead_zone) and m["gain_scale"] == pytest.approx(d.gain_scale)
        assert m["without"]["exists"] is True and m["without"]["period_s"] == pytest.approx(d.without.period_s)
        assert m["vanishes"] is True and m["static_error_bound"] <= m["static_error_limit"]
    assert main(["design", "inner-loop", "--dead-zone", "0.001", "--gain-scale", "0.7", "--law", "motor-only"]) == 0
    text = capsys.readouterr().out
    assert "friction_remedy" in text and "gain_scale: 0.7" in text
