"""``flexlink run`` on FMUs users bring: a bare .fmu (model exchange or co-simulation), a system
file without a controller, a loop that does not converge: results, one-line messages, exit codes."""

from __future__ import annotations

import json

import numpy as np

from cosim.recording import load_run
from flexlink.cli import main


def test_bare_model_exchange_fmu_in_one_command(tmp_path, gemseo_dir, capsys):
    out = tmp_path / "md"
    assert main(["run", str(gemseo_dir / "Mass_Damper.fmu"), "--interface", "model-exchange", "--solver", "cvode",
                 "--rtol", "1e-8", "--json", "--no-plot", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["complete"] and summary["controller"] == "none" and summary["termination"] is None
    meta = json.loads((out / "run.json").read_text())
    assert meta["fmus"]["Mass_Damper"]["interface"] == "model-exchange"
    assert meta["fmus"]["Mass_Damper"]["solver"]["rtol"] == 1e-8
    r = load_run(out)
    assert r.columns == ["Mass_Damper.y"] and np.ptp(r["Mass_Damper.y"]) > 1e-3


def test_solver_option_implies_model_exchange_and_is_refused_for_system_files(tmp_path, gemseo_dir, caplog):
    assert main(["run", str(gemseo_dir / "ramp.fmu"), "--solver", "euler", "--step-size", "0.01", "--no-plot",
                 "--out", str(tmp_path / "r")]) == 0
    assert json.loads((tmp_path / "r" / "run.json").read_text())["fmus"]["ramp"]["interface"] == "model-exchange"
    assert main(["run", "flexlink1dof", "--solver", "euler"]) == 1
    assert "--solver applies when SYSTEM is a .fmu file" in caplog.text


def test_system_file_without_controller_runs_open_loop(tmp_path, gemseo_dir, capsys):
    path = tmp_path / "tp.toml"
    path.write_text(f"""
[system]
name = "third-party"
step_size = 0.01
stop_time = 1.0
[fmus.r]
fmu = "{gemseo_dir / 'ramp.fmu'}"
interface = "model-exchange"
start = {{ "ramp.startTime" = 0.25, "ramp.duration" = 0.5 }}
[fmus.a]
fmu = "{gemseo_dir / 'add.fmu'}"
[[connections]]
from = "r.out"
to = "a.u1"
[recording]
variables = ["a.y"]
""")
    assert main(["run", str(path), "--json", "--out", str(tmp_path / "run")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["controller"] == "none" and summary["steps"] == 100
    y = load_run(tmp_path / "run")["a.y"]
    assert y[0] == 0.0 and abs(y[-1] - 1.0) < 1e-9 and abs(y[50] - 0.5) < 1e-9


def test_unsolvable_loop_is_one_line_and_saves_what_ran(tmp_path, gemseo_dir, caplog):
    path = tmp_path / "loop.toml"
    add = gemseo_dir / "add.fmu"
    path.write_text(f"""
[system]
name = "loop"
step_size = 0.01
stop_time = 1.0
loops = "solve"
[fmus.a]
fmu = "{add}"
start = {{ "add.k1" = 1.0, "add.k2" = 1.0, u2 = 1.0 }}
[fmus.b]
fmu = "{add}"
[[connections]]
from = "a.y"
to = "b.u1"
[[connections]]
from = "b.y"
to = "a.u1"
""")
    assert main(["run", str(path), "--no-plot", "--out", str(tmp_path / "run")]) == 1
    assert "algebraic loop between a, b" in caplog.text and "did not converge" in caplog.text
    assert "Traceback" not in caplog.text
    assert json.loads((tmp_path / "run" / "run.json").read_text())["complete"] is False


def test_exported_ssp_runs_with_flexlink_run(tmp_path, capsys):
    assert main(["export", "ssp", "flexlink1dof", "--out", str(tmp_path / "r.ssp")]) == 0
    assert main(["run", str(tmp_path / "r.ssp"), "--duration", "0.1", "--json", "--no-plot",
                 "--out", str(tmp_path / "run")]) == 0
    out = capsys.readouterr().out
    summary = json.loads(out[out.index("{"):])
    assert summary["system"] == "flexlink1dof" and summary["steps"] == 100 and summary["complete"]
