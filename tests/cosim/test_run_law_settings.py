"""Settings of the control law of a run: ``flexlink run --param``, ``[controller] params`` in a
system file (TOML and SSP), and the main job's choice of the dead-zone remedy (issue 13: "uses the
remedy when it improves both" the tip error over the ramp and the residual vibration)."""

from __future__ import annotations

import json

import pytest

from cosim.errors import PortError, SystemDefinitionError
from cosim.scenario import DEFAULT_LAW, REMEDY_LAW, default_system, law_settings, make_port, remedy_params
from cosim.system_toml import dump_system, load_system
from flexlink.cli import main

pytest.importorskip("fmus")
pytest.importorskip("controller")


def _summary(tmp_path, capsys, *args: str) -> dict:
    out = tmp_path / "run"
    assert main(["run", "--json", "--no-plot", "--out", str(out), *args]) == 0
    return json.loads(capsys.readouterr().out)


def _remedied_system():
    """The default scenario with the remedy designed for its sensors as the system's own law."""
    system = default_system()
    system.default_law = REMEDY_LAW
    system.law_params = remedy_params()
    return system


def test_the_remedy_is_designed_for_the_scenarios_sensors():
    # the design input is the scenario's own gauge noise: sg1 white noise sigma 5e-4 rad, sg2 none
    assert remedy_params() == {"dead_zone_noise": [5e-4, 0.0]}
    port, name = make_port(_remedied_system())
    try:
        assert name == "controller.registry:foc-dz"
    finally:
        port.close()


def test_the_main_job_uses_the_remedy_only_if_it_improves_both_figures(tmp_path, capsys):
    """Issue 13: the main job uses the remedy only if it improves both the tip error over the
    ramp and the residual vibration; both laws run here on the same scenario, compared per axis,
    and the default must be what that rule picks."""
    params = json.dumps(remedy_params()["dead_zone_noise"])
    remedy = _summary(tmp_path / "a", capsys, "--controller", REMEDY_LAW, "--param", f"dead_zone_noise={params}")
    plain = _summary(tmp_path / "b", capsys, "--controller", "foc")["metrics"]
    remedy = remedy["metrics"]
    better = {f"{figure}_{axis}_rad": remedy[f"{figure}_{axis}_rad"] < plain[f"{figure}_{axis}_rad"]
              for axis in ("phi1", "phi2") for figure in ("tip_error_over_ramp", "residual_vibration")}
    expected = REMEDY_LAW if all(better.values()) else "foc"
    assert DEFAULT_LAW == expected, (better, remedy, plain)
    system = default_system()
    assert system.default_law == DEFAULT_LAW
    assert system.law_params == (remedy_params() if DEFAULT_LAW == REMEDY_LAW else {})


def test_param_reaches_the_law_and_the_run_metadata(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--duration", "0.2", "--no-plot", "--out", str(out), "--controller", "foc",
                 "--param", "dead_zone=auto", "--param", "realisation_band=[0.5, 500]"]) == 0
    meta = json.loads((out / "run.json").read_text())
    assert meta["controller_name"] == "controller.registry:foc"
    assert meta["controller_params"] == {"dead_zone": "auto", "realisation_band": [0.5, 500]}


def test_param_overrides_the_systems_own_settings_and_another_law_drops_them():
    system = _remedied_system()
    assert law_settings(system, None, {"gain_scale": 0.9}) == {"dead_zone_noise": [5e-4, 0.0], "gain_scale": 0.9}
    assert law_settings(system, "foc-dz", {"dead_zone_noise": [1e-3, 0.0]}) == {"dead_zone_noise": [1e-3, 0.0]}
    assert law_settings(system, "pd65", {}) == {}   # the system's settings are for its own law


@pytest.mark.parametrize("args, message", [
    (["--controller", "foc", "--param", "deadzone=auto"],
     "unknown parameter(s) deadzone (did you mean 'dead_zone'?)"),
    (["--param", "dead_zone"], "--param 'dead_zone': write it as NAME=VALUE"),
    (["--controller", "pd-test", "--param", "kp=3"], "the PD test port takes no settings"),
    (["--controller", "foc", "--param", "realisation_band=[500, 0.5]"], "cannot build control law 'foc'"),
])
def test_bad_params_are_refused_before_the_run_with_the_fix(tmp_path, caplog, args, message):
    out = tmp_path / "run"
    assert main(["run", "--duration", "0.2", "--no-plot", "--out", str(out), *args]) == 1
    assert message in caplog.text
    assert not out.exists()   # nothing half-written


def test_console_summary_prints_both_figures_per_axis(tmp_path, capsys):
    assert main(["run", "--no-plot", "--duration", "12", "--out", str(tmp_path / "run")]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("tip error over the ramp phi1 ") and "residual vibration (last 2 s) phi1 " in line
    assert line.count(" rad") == 4


def test_toml_controller_params_round_trip_and_checks(tmp_path):
    system = _remedied_system()
    path = dump_system(system, tmp_path / "sys.toml")
    back = load_system(path)
    assert back.default_law == "foc-dz" and back.law_params == {"dead_zone_noise": [5e-4, 0.0]}
    text = path.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[controller.params]", "[controller.paramz]"))
    with pytest.raises(SystemDefinitionError, match=r"unknown key 'paramz' in \[controller\] \(did you mean 'params'\?\)"):
        load_system(bad)
    bad.write_text(text.replace('law = "foc-dz"', "law = 3"))
    with pytest.raises(SystemDefinitionError, match="controller.law must be a control-law name"):
        load_system(bad)


def test_ssp_keeps_the_law_and_its_settings(tmp_path):
    from cosim.ssp import export_ssp, load_ssp

    system = _remedied_system()
    path = export_ssp(system, tmp_path / "robot.ssp")
    back = load_ssp(path, extract_to=tmp_path / "x")
    assert back.default_law == "foc-dz" and back.law_params == {"dead_zone_noise": [5e-4, 0.0]}


def test_no_commands_means_no_law_to_set(tmp_path):
    from cosim.system import System

    s = System("bare", 0.1, 1.0)
    assert make_port(s) == (None, "none")
    with pytest.raises(PortError, match="has no controller commands"):
        make_port(s, None, {"dead_zone": "auto"})
