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
    for png in ("response_tip.png", "response_commands.png", "map_ss_tip_error_rad.png", "distributions.png",
                "sensitivities.png", "nyquist.png"):
        assert (out / "report" / png).stat().st_size > 1000, png
        assert png in html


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
