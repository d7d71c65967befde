"""Isolated runs (`flexlink run --isolate`, `cosim.isolation.run_isolated`): a crashing FMU becomes a
StepError naming it with the results saved, a stuck FMU is killed at the time limit, Ctrl-C stops
the child, and a normal run gives the same result as in process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.builtin import builtin_system
from cosim.errors import RunTimeout, StepError
from cosim.isolation import run_isolated
from cosim.master import Master
from cosim.recording import load_run
from cosim.system import System

pytest.importorskip("fmus")

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def crasher(tmp_path_factory):
    from fmus.build import build_fmu

    out = tmp_path_factory.mktemp("crasher")
    return {v: build_fmu("Crasher", v, out, models_dir=ROOT / "tests" / "campaigns" / "crash_fmu") for v in (2, 3)}


def _shm() -> set[str]:
    return set(os.listdir("/dev/shm")) if os.path.isdir("/dev/shm") else set()


@pytest.mark.parametrize("fmi", [2, 3])
def test_a_crashing_fmu_is_named_and_the_results_are_kept(tmp_path, crasher, fmi):
    before = _shm()
    s = (System("crash", 0.01, 2.0).add_fmu("e", "Encoder", fmi=fmi)
         .add_fmu("c", crasher[fmi], start={"crash_time": 0.505}).record("c.y", "e.theta_meas"))
    with pytest.raises(StepError) as info:
        run_isolated(s, out_dir=tmp_path / "r")
    err = info.value
    assert (err.instance, err.function, err.crash, err.step) == ("c", f"fmi{fmi}DoStep", "SIGABRT", 50)
    assert err.time == pytest.approx(0.5)
    assert f"FMU instance 'c' crashed the process (SIGABRT) in fmi{fmi}DoStep at t = 0.5 s (step 50)" in str(err)
    assert len(err.result.time) == 51 and err.result.time[-1] == pytest.approx(0.5)
    back = load_run(tmp_path / "r")
    assert not back.complete and back.metadata["failure"]["kind"] == "crash" and len(back.time) == 51
    assert _shm() <= before  # nothing left in /dev/shm


def test_a_stuck_fmu_is_killed_at_the_time_limit(tmp_path, crasher):
    s = System("hang", 0.01, 5.0).add_fmu("c", crasher[2], start={"hang_time": 0.3}).record("c.y")
    t0 = time.monotonic()
    with pytest.raises(RunTimeout, match="the isolated FMU process was killed") as info:
        run_isolated(s, out_dir=tmp_path / "r", timeout=1.0)
    assert time.monotonic() - t0 < 30.0
    assert info.value.step == 29 and len(info.value.result.time) == 30
    assert load_run(tmp_path / "r").metadata["failure"]["kind"] == "timeout"


def test_isolated_run_equals_the_run_in_process():
    from cosim.scenario import make_port

    s = builtin_system("flexlink1dof")
    s.settings.stop_time = 0.5
    iso = run_isolated(s, lambda system: make_port(system)[0])
    port, _ = make_port(s)
    with Master(s) as m:
        ref = m.run(port)
    port.close()
    assert iso.columns == ref.columns and np.array_equal(iso.data, ref.data) and iso.complete


def test_errors_of_the_child_arrive_unchanged(test_fmu):
    s = System("d", 0.1, 10.0).add_fmu("s", test_fmu("Stair", 2), start={"discard_time": 2.05, "terminate_time": -1.0})
    with pytest.raises(StepError) as iso:
        run_isolated(s)
    with Master(s) as m, pytest.raises(StepError) as ref:
        m.run()
    assert str(iso.value) == str(ref.value) and iso.value.crash is None
    assert np.array_equal(iso.value.result.data, ref.value.result.data)


def _flexlink(*args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    entry = "import sys; from flexlink.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.Popen([sys.executable, "-c", entry, *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _toml(tmp_path, fmu, start: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(f"""
[system]
name = "c"
step_size = 0.01
stop_time = 10.0
[fmus.c]
fmu = "{fmu}"
start = {{ {start} }}
[recording]
variables = ["c.y"]
""")
    return path


def test_cli_crash_is_one_line_and_exit_1(tmp_path, crasher):
    proc = _flexlink("run", str(_toml(tmp_path, crasher[2], "crash_time = 0.305")), "--isolate", "--no-plot",
                     "--out", str(tmp_path / "r"))
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    lines = [ln for ln in err.splitlines() if ln.startswith("ERROR flexlink.cli")]
    assert len(lines) == 1 and "FMU instance 'c' crashed the process (SIGABRT) in fmi2DoStep at t = 0.3 s" in lines[0]
    assert "Traceback" not in err and "Fatal Python error" not in err
    assert len(load_run(tmp_path / "r").time) == 31


def test_cli_ctrl_c_stops_a_stuck_isolated_run(tmp_path, crasher):
    proc = _flexlink("run", str(_toml(tmp_path, crasher[2], "hang_time = 0.2")), "--isolate", "--no-plot",
                     "--out", str(tmp_path / "r"))
    time.sleep(3.0)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    meta = json.loads((tmp_path / "r" / "run.json").read_text())
    assert meta["complete"] is False and "KeyboardInterrupt" in meta["interrupted"]
    assert "Traceback" not in err
