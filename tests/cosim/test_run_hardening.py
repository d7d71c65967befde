"""`flexlink run` and the master against bad input: one line, exit 1, nothing half-written; wall-clock
limits; non-finite FMU outputs; stale extraction folders."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.errors import FmuFileError, NonFiniteOutput, RunTimeout, SystemDefinitionError
from cosim.fmu_file import FmuFile
from cosim.master import Master
from cosim.system import System
from cosim.system_toml import load_system
from flexlink.cli import main

pytest.importorskip("fmus")


@pytest.mark.parametrize("argv,match", [
    (["--duration", "-1"], "--duration -1.0 must be a finite number of seconds > 0"),
    (["--duration", "nan"], "--duration nan must be"),
    (["--duration", "inf"], "--duration inf must be"),
    (["--duration", "1e12"], r"the run would record [\d,]+ rows x \d+ columns = .* GiB, more than the"),
    (["--timeout", "0"], "--timeout 0.0 must be a finite number of seconds > 0"),
])
def test_bad_command_line_values_are_one_line(tmp_path, caplog, argv, match):
    import re

    out = tmp_path / "run"
    assert main(["run", "flexlink1dof", "--no-plot", "--out", str(out), *argv]) == 1
    assert re.search(match, caplog.text), caplog.text
    assert "Traceback" not in caplog.text
    assert not out.exists() or not any(out.iterdir())  # nothing half-written, no empty folder left
    assert not out.exists()


def test_out_must_be_a_writable_folder(tmp_path, caplog):
    f = tmp_path / "a-file"
    f.write_text("x")
    assert main(["run", "flexlink1dof", "--out", str(f)]) == 1
    assert f"--out {f} is a file" in caplog.text
    locked = tmp_path / "ro"
    locked.mkdir()
    os.chmod(locked, 0o500)
    try:
        if os.access(locked, os.W_OK):  # root ignores the mode: use a path that cannot exist
            target = Path("/proc/flexlink-test/run")
        else:
            target = locked / "run"
        assert main(["run", "flexlink1dof", "--out", str(target)]) == 1
        assert f"cannot write the run folder {target}" in caplog.text
    finally:
        os.chmod(locked, 0o700)


@pytest.mark.parametrize("line,match", [
    ('start_time = "abc"', r"\[system\].start_time = 'abc' must be a int or float"),
    ("start_time = [1, 2]", r"\[system\].start_time = \[1, 2\] must be a int or float"),
    ("start_time = true", r"\[system\].start_time = True has the wrong type"),
    ("step_size = inf", r"step_size = inf must be a finite number of seconds"),
    ("stop_time = inf", r"stop_time = inf must be a finite number of seconds"),
    ("step_size = 1e-300", r"the run would record .* GiB, more than the .* GiB of memory available"),
    ('nan = "ignore"', r"nan = 'ignore' unknown; use one of \('error', 'warn'\)"),
])
def test_bad_system_values(tmp_path, caplog, line, match):
    import re

    values = {"name": '"x"', "step_size": "0.001", "stop_time": "1.0"}
    key, value = line.split(" = ", 1)
    values[key] = value
    head = "\n".join(f"{k} = {v}" for k, v in values.items())
    path = tmp_path / "s.toml"
    path.write_text(f"[system]\n{head}\n[fmus.e]\nfmu = \"Encoder\"\n[recording]\nvariables = [\"e.theta_meas\"]\n")
    assert main(["run", str(path), "--no-plot", "--out", str(tmp_path / "r")]) == 1
    assert re.search(match, caplog.text), caplog.text
    assert "Traceback" not in caplog.text


def test_broken_archives_are_refused_with_the_reason(tmp_path, gemseo_dir):
    src = gemseo_dir / "ramp.fmu"
    data = bytearray(src.read_bytes())
    with zipfile.ZipFile(src) as z:
        info = next(i for i in z.infolist() if i.filename.endswith(".so"))
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 200
    data[start:start + 50] = bytes(b ^ 0xFF for b in data[start:start + 50])
    (tmp_path / "corrupt.fmu").write_bytes(bytes(data))
    with pytest.raises(FmuFileError, match="is not a valid zip archive .*decompressing"):
        FmuFile.open(tmp_path / "corrupt.fmu")
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(tmp_path / "fmi1.fmu", "w") as zout:
        for i in zin.infolist():
            body = zin.read(i.filename)
            if i.filename == "modelDescription.xml":
                body = body.replace(b'fmiVersion="2.0"', b'fmiVersion="1.0"')
            zout.writestr(i.filename, body)
    with pytest.raises(FmuFileError, match="is FMI 1.0; only FMI 2.0 and 3.0 FMUs are supported"):
        FmuFile.open(tmp_path / "fmi1.fmu")


@pytest.mark.parametrize("kernel", [True, False])
def test_wall_clock_limit_stops_the_run_with_results(tmp_path, kernel):
    from cosim.builtin import builtin_system
    from cosim.scenario import make_port

    s = builtin_system("flexlink1dof")
    s.settings.stop_time = 600.0
    port, _ = make_port(s)
    with Master(s, kernel=kernel) as m, pytest.raises(RunTimeout, match="exceeded its time limit of 0.3 s") as info:
        m.run(port, timeout=0.3, out_dir=tmp_path / "r")
    port.close()
    r = info.value.result
    assert 0 < r.time[-1] < 600.0 and not r.complete
    meta = json.loads((tmp_path / "r" / "run.json").read_text())
    assert meta["failure"]["kind"] == "timeout" and meta["failure"]["step"] == info.value.step


@pytest.mark.parametrize("kernel", [True, False])
def test_non_finite_output_stops_the_run_naming_it(tmp_path, gemseo_dir, kernel):
    s = (System("nan", 0.01, 1.0).add_fmu("r", gemseo_dir / "ramp.fmu", start={"ramp.startTime": 0.5})
         .add_fmu("a", gemseo_dir / "add.fmu", start={"add.k2": float("inf")}).connect("r.out", "a.u1")
         .record("a.y", "r.out"))
    # a.y = r.out + inf * u2 (u2 = 0): 0 * inf is NaN from the first point on
    with Master(s, kernel=kernel) as m, pytest.raises(NonFiniteOutput) as info:
        m.run(out_dir=tmp_path / "r")
    err = info.value
    assert (err.instance, err.variable, err.step) == ("a", "y", 0) and np.isnan(err.value)
    assert "FMU instance 'a' output 'y' is nan at t = 0 s (step 0)" in str(err)
    assert json.loads((tmp_path / "r" / "run.json").read_text())["failure"]["kind"] == "non-finite"
    s.settings.nan = "warn"
    with Master(s, kernel=kernel) as m:
        r = m.run()
    assert r.complete and np.all(np.isnan(r["a.y"])) and r.metadata["non_finite"] == {"a.y": 0.0}


def test_stale_extraction_folders_of_dead_processes_are_removed(gemseo_dir):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    stale = Path(tempfile.gettempdir()) / f"flexlink-cosim-{dead}-abcd"
    stale.mkdir()
    (stale / "junk").write_bytes(b"x" * 1000)
    mine = Path(tempfile.mkdtemp(prefix=f"flexlink-cosim-{os.getpid()}-"))
    try:
        with Master(System("x", 0.1, 0.2).add_fmu("r", gemseo_dir / "ramp.fmu")) as m:
            m.run()
        assert not stale.exists() and mine.exists()
    finally:
        import shutil

        shutil.rmtree(mine, ignore_errors=True)
        shutil.rmtree(stale, ignore_errors=True)


def test_typos_get_a_suggestion(capsys):
    with pytest.raises(SystemExit):
        main(["rn"])
    err = capsys.readouterr().err
    assert "invalid choice: 'rn'" in err and "did you mean 'run'?" in err
    with pytest.raises(SystemExit):
        main(["campaign", "lst"])
    assert "did you mean 'list'?" in capsys.readouterr().err


def test_load_system_keeps_start_time_a_number(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[system]\nname = "x"\nstep_size = 0.01\nstop_time = 1\nstart_time = 0.5\n[fmus.r]\nfmu = "Encoder"\n')
    assert load_system(path, check=False).settings.start_time == 0.5
    with pytest.raises(SystemDefinitionError, match="must be a finite number of seconds"):
        System("x", float("nan"), 1.0).add_fmu("r", "Encoder").check()
