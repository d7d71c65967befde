"""``flexlink run``: default scenario, user systems, JSON summary, clean errors."""

from __future__ import annotations

import json

import pytest

from flexlink.cli import main

pytest.importorskip("fmus")


def test_default_scenario_json(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--duration", "0.5", "--json", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["folder"] == str(out) and summary["complete"] and summary["steps"] == 250
    assert summary["system"] == "flexlink2dof-fig9" and summary["step_size"] == 0.002
    assert summary["timing"]["real_time_factor"] > 0 and "port.q1.max_abs" in summary["metrics"]
    for name in ("results.npz", "run.json", "summary.json", "plot.png"):
        assert (out / name).is_file()
    meta = json.loads((out / "run.json").read_text())
    assert meta["fmus"]["sg1"]["start_values"]["offset"] == 0.0034
    assert meta["seeds"] == {"sg1.seed": 1}


def test_user_system_file_and_builtin_name(tmp_path, capsys):
    from cosim.builtin import system_path

    text = system_path("flexlink1dof").read_text().replace('name = "flexlink1dof"', 'name = "mine"')
    (tmp_path / "mine.toml").write_text(text)
    assert main(["run", str(tmp_path / "mine.toml"), "--duration", "0.2", "--controller", "pd-test",
                 "--no-plot", "--out", str(tmp_path / "a")]) == 0
    assert (tmp_path / "a" / "results.npz").is_file() and not (tmp_path / "a" / "plot.png").exists()
    assert "done: 200 steps" in capsys.readouterr().out
    assert main(["run", "flexlink1dof", "--fmi", "3", "--duration", "0.1", "--json", "--out", str(tmp_path / "b")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["system"] == "flexlink1dof" and summary["controller"] == "controller.registry:dalpha"
    assert summary["steps"] == 100


def test_bad_system_file_is_one_clean_line(tmp_path, caplog):
    bad = tmp_path / "bad.toml"
    bad.write_text('[system]\nname = "x"\nstep_size = 0.01\nstop_time = 1\n[fmus.r]\nfmu = "Encoder"\nstrat = 1\n')
    assert main(["run", str(bad)]) == 1
    assert "unknown key 'strat' in [fmus.r]" in caplog.text


def test_run_folder_must_be_fresh(tmp_path, caplog):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "f").write_text("")
    assert main(["run", "--duration", "0.1", "--out", str(tmp_path / "x")]) == 1
    assert "not empty" in caplog.text
