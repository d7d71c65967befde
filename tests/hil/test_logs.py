"""Every frame of a session recorded to BLF and ASC; replay offline; torques -> StrainGauge CSV."""

from __future__ import annotations

import csv
import subprocess

import numpy as np
import pytest

from hil_session import FLEXLINK, finish
from cosim.builtin import builtin_system
from cosim.master import Master
from cosim.port import OpenLoopPort
from cosim.recording import load_run
from controller.registry import make_law
from hil.lockstep import child_env
from hil.replay import replay_log, torques_to_csv


def test_logs_replay_and_torque_playback(session, tmp_path) -> None:
    ctrl_log, rig_log = tmp_path / "ctrl.asc", tmp_path / "rig.blf"
    ctrl = session.controller("foc", "--log", str(ctrl_log))
    rig = session.rig("lockstep", 0.5, "rig", "flexlink2dof", "--log", str(rig_log))
    assert finish(rig)[0] == 0
    assert finish(ctrl)[0] == 0
    for log in (ctrl_log, rig_log):
        report = replay_log(log, make_law("foc"))
        assert report["steps"] == 251 and report["compared"] == 251, report
        assert report["worse_than_half_lsb"] == 0 and report["rejected"] == 0
        assert 0 < report["max_abs_command_diff_V"] <= report["command_lsb_V"] / 2 + 1e-12
    # a different controller is told apart by the same replay
    other = replay_log(ctrl_log, make_law("pd65"))
    assert other["worse_than_half_lsb"] > 0
    # the command line
    cli = subprocess.run([*FLEXLINK, "replay", str(rig_log), "--controller", "foc", "--json",
                          "--torques-csv", str(tmp_path / "cli.csv")],
                         env=child_env(), capture_output=True, text=True, timeout=60)
    assert cli.returncode == 0, cli.stderr
    assert '"worse_than_half_lsb": 0' in cli.stdout

    # torques of the log -> playback file -> the StrainGauge FMU injects exactly them
    csv_path = tmp_path / "sg1.csv"
    n = torques_to_csv(rig_log, csv_path, channel=1)
    assert n == 251
    with open(csv_path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time", "value"]
    t = np.array([float(r[0]) for r in rows[1:]])
    v = np.array([float(r[1]) for r in rows[1:]])
    assert np.all(np.diff(t) > 0) and t[0] == 0.0
    logged = load_run(session.tmp / "rig")
    assert np.allclose(v, logged["sg1.Gamma_meas"], atol=0.5e-6 + 1e-12)  # the torque frame's LSB
    system = builtin_system("flexlink2dof")
    system.set_start("sg1.playback_file", str(csv_path))
    system.set_start("sg1.disturbance_unit", 0)
    system.record("sg1.gamma")
    with Master(system) as m:
        run = m.run(OpenLoopPort(["q1", "q2"], lambda _t: (0.0, 0.0), list(system.measured)), duration=0.5)
    assert np.allclose(run["time"], t)
    assert np.allclose(run["sg1.gamma"], v, rtol=0, atol=1e-12)


def test_fd_session_logged_and_replayed(session, tmp_path) -> None:
    """The CAN FD layout in BLF and ASC logs: the same replay (full step numbers in the frames)."""
    ctrl_log, rig_log = tmp_path / "ctrl.asc", tmp_path / "rig.blf"
    ctrl = session.controller("dalpha", "--fd", "--log", str(ctrl_log))
    rig = session.rig("lockstep", 0.3, "rig", "flexlink1dof", "--fd", "--log", str(rig_log))
    assert finish(rig)[0] == 0
    assert finish(ctrl)[0] == 0
    for log in (ctrl_log, rig_log):
        report = replay_log(log, make_law("dalpha"))
        assert report["layout"] == "fd" and report["steps"] == 301 and report["compared"] == 301, report
        assert report["worse_than_half_lsb"] == 0 and report["rejected"] == 0
    assert torques_to_csv(rig_log, tmp_path / "sg.csv", channel=1) == 301


def test_replay_errors_are_ours(tmp_path) -> None:
    from hil.errors import LinkError

    with pytest.raises(LinkError, match="does not exist"):
        replay_log(tmp_path / "none.blf", make_law("foc"))
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(LinkError, match=".blf or .asc"):
        torques_to_csv(tmp_path / "x.txt", tmp_path / "y.csv")
