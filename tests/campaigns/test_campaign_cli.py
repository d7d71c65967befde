"""``flexlink campaign run | list | report``."""

from __future__ import annotations

import json

import tomli_w

from flexlink.cli import main

CAMPAIGN = {
    "campaign": {"name": "cli-test"},
    "base": {"robot": "2dof", "duration": 0.6, "move_start": 0.05, "move_duration": 0.3, "ss_window": 0.1},
    "grid": {"controller": ["foc", "pd65"], "offset": [0.0, 0.01], "noise_sigma": [0.0, 5e-4]},
}


def test_run_json_then_report(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text(tomli_w.dumps(CAMPAIGN))
    out = tmp_path / "out"
    assert main(["campaign", "run", str(f), "--out", str(out), "--workers", "0", "--json"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["runs"] == 8 and doc["status"] == {"ok": 8} and doc["skipped"] == 0
    assert "runs done" in captured.err and "ETA" in captured.err          # plain progress lines (no tty)
    assert main(["campaign", "run", str(f), "--out", str(out), "--workers", "0", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["skipped"] == 8             # resumed: nothing to do
    assert main(["campaign", "report", str(out)]) == 0
    page = out / "report" / "report.html"
    assert capsys.readouterr().out.strip() == str(page)
    html = page.read_text()
    # one response figure per scenario (offset x noise), comparing the two controllers
    scenarios = [f"response_tip_{k}.png" for k in range(1, 5)] + [f"response_commands_{k}.png" for k in range(1, 5)]
    for png in (*scenarios, "map_ss_tip_error_rad.png", "distributions.png", "sensitivities.png", "nyquist.png"):
        assert (out / "report" / png).stat().st_size > 1000, png
        assert png in html
    assert not (out / "report" / "response_tip_5.png").exists()
    assert "offset = 0.01, noise_sigma = 0.0005" in html or "noise_sigma = 0.0005, offset = 0.01" in html


def test_response_groups_compare_controllers_per_scenario():
    from campaigns.report import MAX_RESPONSE_GROUPS, MAX_RESPONSES, response_groups

    rows = [{"run_id": f"{c}{m}{r}", "repeat": r, "p.controller": c, "p.move_duration": m, "p.seed": r}
            for c in ("foc", "ioc57", "ioc59") for m in (0.2, 0.3) for r in (0, 1)]
    groups = response_groups(rows)
    assert [t for t, _ in groups] == ["move_duration = 0.2", "move_duration = 0.3"]
    assert all(sorted(x["p.controller"] for x in g) == ["foc", "ioc57", "ioc59"] and
               all(x["repeat"] == 0 for x in g) for _, g in groups)
    many = [{"run_id": str(i), "p.controller": "foc", "p.offset": i % 10, "p.noise_sigma": i} for i in range(100)]
    groups = response_groups(many)
    assert len(groups) == MAX_RESPONSE_GROUPS and all(len(g) <= MAX_RESPONSES for _, g in groups)


def test_list_and_clean_errors(tmp_path, capsys, caplog):
    assert main(["campaign", "list"]) == 0
    listing = capsys.readouterr().out
    assert "robustness-map" in listing and "paper2-force" in listing
    bad = dict(CAMPAIGN, grid={"ofset": [0.0]})
    f = tmp_path / "bad.toml"
    f.write_text(tomli_w.dumps(bad))
    assert main(["campaign", "run", str(f), "--out", str(tmp_path / "o")]) == 1
    assert "did you mean 'offset'" in caplog.text
    assert not (tmp_path / "o").exists()                                     # refused before any run


def test_report_draws_metric_curves_over_a_single_swept_parameter(tmp_path):
    from campaigns import CampaignSpec, run_campaign
    from campaigns.executors import InlineExecutor
    from campaigns.report import write_report

    spec = CampaignSpec.from_dict({
        "campaign": {"name": "curves", "record": False},
        "base": {"robot": "2dof", "duration": 1.5, "move_start": 0.05, "ss_window": 0.2},
        "grid": {"controller": ["foc", "ioc59"], "move_duration": [0.3, 0.5]},
    })
    run_campaign(spec, tmp_path / "r", executor=InlineExecutor())
    page = write_report(tmp_path / "r")
    assert (page.parent / "curves_move_duration.png").stat().st_size > 1000
    assert "curves_move_duration.png" in page.read_text()
    assert not list(page.parent.glob("map_*.png"))       # one swept number: no 2-D map
