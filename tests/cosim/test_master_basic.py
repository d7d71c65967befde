"""The master on third-party FMUs: agreement with fmpy.simulate_fmu, reruns, recording, failures."""

from __future__ import annotations

import json

import fmpy
import numpy as np
import pytest

from cosim.errors import PortError, StepError
from cosim.master import Master, run_system
from cosim.port import OpenLoopPort
from cosim.recording import load_run
from cosim.system import System

pytestmark = pytest.mark.usefixtures("both_engines")  # every test on the kernel and the Python path


@pytest.mark.parametrize("name,outputs,start", [
    ("ramp.fmu", ["out"], {"ramp.duration": 0.5, "ramp.height": 2.0}),
    ("MassSpringSystem.fmu", ["x1", "x2", "v1", "v2"], {"k1": 2.0, "m2": 1.5}),
    ("FMU3Model.fmu", ["output"], {"input": 1.5}),
])
def test_single_fmu_matches_simulate_fmu(gemseo_dir, name, outputs, start):
    path = gemseo_dir / name
    sysdef = System("one", step_size=0.01, stop_time=2.0).add_fmu("m", path, start=start)
    sysdef.record(*[f"m.{o}" for o in outputs])
    result = run_system(sysdef)
    ref = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", step_size=0.01, output_interval=0.01,
                            stop_time=2.0, start_values=start, output=outputs)
    assert len(result.time) == len(ref) == 201
    np.testing.assert_allclose(result.time, ref["time"], rtol=0, atol=1e-12)
    for o in outputs:
        assert np.max(np.abs(result[f"m.{o}"] - ref[o])) <= 1e-12 * max(1.0, np.max(np.abs(ref[o])))
    assert np.ptp(result[f"m.{outputs[0]}"]) > 0.1  # something happened


def test_rerun_is_bit_identical_and_record_every(gemseo_dir):
    sysdef = System("two", 0.01, 1.0, record_every=5).add_fmu("s", gemseo_dir / "MassSpringSystem.fmu").record("s.x1")
    with Master(sysdef) as master:
        a = master.run()
        b = master.run()
        c = master.run(duration=0.5)
    assert np.array_equal(a.data, b.data)
    assert len(a.time) == 21 and np.allclose(a.time[:3], [0.0, 0.05, 0.1])
    assert np.array_equal(c.data, a.data[: len(c.time)])


def test_saved_run_folder(tmp_path, gemseo_dir):
    sysdef = System("saved", 0.01, 0.5).add_fmu("r", gemseo_dir / "ramp.fmu", start={"ramp.height": 3.0}).record("r.out")
    run_system(sysdef, out_dir=tmp_path / "run")
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["complete"] and meta["fmus"]["r"]["start_values"] == {"ramp.height": 3.0}
    assert len(meta["fmus"]["r"]["sha256"]) == 64 and meta["master"]["algorithm"] == "gauss-seidel"
    back = load_run(tmp_path / "run")
    assert back["r.out"][-1] == pytest.approx(1.5)
    assert not list((tmp_path / "run").glob("*.tmp"))


def test_midrun_fatal_error_saves_partial_results(tmp_path, gemseo_dir, lowpass_fmu):
    sysdef = (System("fail", 0.01, 1.0).add_fmu("r", gemseo_dir / "ramp.fmu")
              .add_fmu("f", lowpass_fmu, start={"fail_at": 0.5}).connect("r.out", "f.u").record("f.y", "r.out"))
    with pytest.raises(StepError) as info:
        run_system(sysdef, out_dir=tmp_path / "partial")
    err = info.value
    assert err.instance == "f" and err.step == 50 and err.time == pytest.approx(0.5)
    assert err.status == 4 and "passed fail_at = 0.5" in str(err)   # the FMU's own message
    assert "saved in" in str(err)
    back = load_run(tmp_path / "partial")
    assert not back.complete and len(back.time) == 51 and back.time[-1] == pytest.approx(0.5)
    assert back.metadata["failure"]["step"] == 50
    assert back["f.y"][-1] > 0.3


def test_jacobi_and_gauss_seidel_differ_by_one_step_delay(gemseo_dir, lowpass_fmu):
    """ramp -> low-pass: Jacobi feeds the filter the ramp at t_k, Gauss-Seidel at t_{k+1}."""
    def run(alg):
        sysdef = (System("jgs", 0.01, 1.0, algorithm=alg).add_fmu("r", gemseo_dir / "ramp.fmu")
                  .add_fmu("f", lowpass_fmu, start={"T": 0.05}).connect("r.out", "f.u").record("f.y"))
        return run_system(sysdef)["f.y"]

    jac, gs = run("jacobi"), run("gauss-seidel")
    # shifting the ramp by one step shifts the filter output by Ts * slope (slope 1/s)
    assert np.max(np.abs(gs - jac)) == pytest.approx(0.01, rel=0.05)


def test_open_loop_port_and_port_checks(gemseo_dir):
    sysdef = (System("ol", 0.01, 0.2).add_fmu("a", gemseo_dir / "add.fmu", start={"add.k1": 2.0})
              .command("q", "a.u1").measure("y", "a.y").record("a.y"))
    # a.y depends on a.u1 and the port feeds a.u1 from a.y: that is an algebraic loop ...
    with pytest.raises(Exception, match="algebraic loop"):
        run_system(sysdef, OpenLoopPort(["q"], lambda t: [t], ["y"]))
    sysdef = System("ol", 0.01, 0.2).add_fmu("a", gemseo_dir / "add.fmu", start={"add.k1": 2.0}).command("q", "a.u1").record("a.y")
    result = run_system(sysdef, OpenLoopPort(["q"], lambda t: [t]))
    np.testing.assert_allclose(result["a.y"], 2.0 * result.time, atol=1e-12)   # direct feedthrough at t_k
    np.testing.assert_allclose(result["port.q"], result.time, atol=1e-15)
    with pytest.raises(PortError, match="pass a controller port"):
        run_system(sysdef)
    with pytest.raises(PortError, match="do not match"):
        run_system(sysdef, OpenLoopPort(["u"], lambda t: [t]))


def test_controller_exception_keeps_partial_results(tmp_path, gemseo_dir):
    def command(t):
        if t > 0.1 + 1e-9:
            raise RuntimeError("controller crashed")
        return [t]

    sysdef = System("crash", 0.01, 1.0).add_fmu("a", gemseo_dir / "add.fmu").command("q", "a.u1").record("a.y")
    with pytest.raises(RuntimeError, match="controller crashed"):
        run_system(sysdef, OpenLoopPort(["q"], command), out_dir=tmp_path / "c")
    back = load_run(tmp_path / "c")
    assert not back.complete and len(back.time) == 11
    assert "controller crashed" in back.metadata["interrupted"]


def test_duration_beyond_stop_time_refused(gemseo_dir):
    from cosim.errors import CosimError

    sysdef = System("d", 0.01, 1.0).add_fmu("r", gemseo_dir / "ramp.fmu").record("r.out")
    with pytest.raises(CosimError, match="exceeds the system's stop_time"):
        run_system(sysdef, duration=2.0)
