"""``flexlink export ssp`` and ``flexlink export container``: built-in names and TOML files."""

from __future__ import annotations

import pytest

from flexlink.cli import main

pytest.importorskip("fmus")


def test_export_ssp_builtin_and_open_loop(tmp_path, capsys):
    from cosim.ssp import load_ssp

    assert main(["export", "ssp", "flexlink2dof", "--out", str(tmp_path / "robot.ssp")]) == 0
    assert "controller signals as system connectors" in capsys.readouterr().out
    back = load_ssp(tmp_path / "robot.ssp", extract_to=tmp_path / "a")
    assert list(back.commands) == ["q1", "q2"]
    assert main(["export", "ssp", "flexlink1dof", "--fmi", "3", "--open-loop", "--command", "q=0.6",
                 "--out", str(tmp_path / "ol.ssp")]) == 0
    back = load_ssp(tmp_path / "ol.ssp", extract_to=tmp_path / "b")
    assert back.components["amp"].start["u"] == 0.6 and back.commands == {"q": "amp.u"}
    assert back.check().files["plant"].fmi_version == 3


def test_export_container_from_toml(tmp_path, capsys):
    from fmpy.validation import validate_fmu

    from cosim.builtin import system_path

    toml = tmp_path / "mine.toml"
    toml.write_text(system_path("flexlink1dof").read_text().replace('name = "flexlink1dof"', 'name = "mine"'))
    out = tmp_path / "mine.fmu"
    assert main(["export", "container", str(toml), "--out", str(out), "--output", "theta_l=plant.theta_l"]) == 0
    assert "outputs theta_m, Gamma_c, theta_l" in capsys.readouterr().out
    assert validate_fmu(str(out)) == []


def test_export_errors_are_one_line(tmp_path, caplog):
    assert main(["export", "ssp", "nosuch", "--out", str(tmp_path / "x.ssp")]) == 1
    assert "no built-in system 'nosuch'" in caplog.text
    assert main(["export", "ssp", "flexlink1dof", "--command", "q", "--out", str(tmp_path / "x.ssp")]) == 1
    assert "--command 'q': write NAME=VALUE" in caplog.text
    assert main(["export", "container", "flexlink1dof", "--output", "x=plant.nope",
                 "--out", str(tmp_path / "x.fmu")]) == 1
    assert "has no variable 'nope'" in caplog.text
    assert not (tmp_path / "x.ssp").exists() and not (tmp_path / "x.fmu").exists()
