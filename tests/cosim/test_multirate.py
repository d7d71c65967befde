"""Instances at their own step (multi-rate): N doSteps per communication step with inputs held,
bit-identical to fmpy.simulate_fmu at the fine step (binary-fraction steps, so that both make the
same doStep calls: t_k = k h exactly)."""

from __future__ import annotations

import json

import fmpy
import numpy as np
import pytest

from cosim.errors import SystemDefinitionError
from cosim.master import Master
from cosim.system import System

pytestmark = pytest.mark.usefixtures("both_engines")  # every test on the kernel and the Python path

H = 1 / 64
N = 8


def test_fast_instance_is_bit_identical_to_simulate_fmu_at_its_step(tmp_path, gemseo_dir):
    path = gemseo_dir / "MassSpringSystem.fmu"
    s = System("mr", H, 2.0).add_fmu("m", path, step_size=H / N, start={"k1": 2.0}).record("m.x1", "m.v2")
    with Master(s, fmu_logging=False) as m:
        r = m.run(out_dir=tmp_path / "run")
    ref = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", step_size=H / N, output_interval=H / N,
                            stop_time=2.0, start_values={"k1": 2.0}, output=["x1", "v2"])
    assert len(r.time) == 129 and len(ref) == 8 * 128 + 1
    assert np.array_equal(r["m.x1"], ref["x1"][::N]) and np.array_equal(r["m.v2"], ref["v2"][::N])
    # ... and it is not what the FMU gives at the communication step (its internal Euler sees h)
    ref_h = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", step_size=H, output_interval=H, stop_time=2.0,
                              start_values={"k1": 2.0}, output=["x1"])
    assert np.max(np.abs(ref_h["x1"] - r["m.x1"])) > 1e-3
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["fmus"]["m"]["step_size"] == H / N


def test_inputs_are_held_over_the_communication_step(gemseo_dir):
    """ramp (communication step) -> MassSpringSubSystem2 (8 doSteps per step): the fast FMU sees
    the ramp's value at t_k over the whole of [t_k, t_k+1) (Jacobi), exactly as fmpy does with a
    piecewise-constant input table."""
    s = System("mr", H, 2.0, algorithm="jacobi")
    s.add_fmu("r", gemseo_dir / "ramp.fmu", start={"ramp.height": 0.5, "ramp.duration": 1.0, "ramp.startTime": 0.25})
    s.add_fmu("b", gemseo_dir / "MassSpringSubSystem2.fmu", step_size=H / N)
    s.connect("r.out", "b.x1").record("r.out", "b.x2")
    with Master(s, fmu_logging=False) as m:
        r = m.run()
    rows = []
    for k, (t, u) in enumerate(zip(r.time, r["r.out"])):
        if k:
            rows.append((t, r["r.out"][k - 1]))
        rows.append((t, u))
    table = np.array(rows, dtype=[("time", np.float64), ("x1", np.float64)])
    ref = fmpy.simulate_fmu(str(gemseo_dir / "MassSpringSubSystem2.fmu"), fmi_type="CoSimulation",
                            step_size=H / N, output_interval=H / N, stop_time=2.0, input=table, output=["x2"])
    assert np.array_equal(r["b.x2"], ref["x2"][::N])
    assert np.ptp(r["b.x2"]) > 0.1


@pytest.mark.parametrize("step,match", [
    (0.003, r"step_size = 0.003 does not divide the communication step 0.01 \(ratio 3.33333\); use 0.01/N"),
    (0.02, r"step_size = 0.02 must be a number in \(0, 0.01\]"),
    (-1e-3, r"must be a number in"),
    ("fast", r"step_size = 'fast' must be a number"),
])
def test_step_size_must_divide_the_communication_step(gemseo_dir, step, match):
    s = System("mr", 0.01, 1.0).add_fmu("m", gemseo_dir / "ramp.fmu", step_size=step)
    with pytest.raises(SystemDefinitionError, match=match):
        s.check()


def test_equal_step_size_is_single_rate(gemseo_dir):
    s = System("mr", 0.01, 1.0).add_fmu("m", gemseo_dir / "ramp.fmu", step_size=0.01)
    assert s.check().drives["m"].substeps == 1
    s = System("mr", 0.002, 1.0).add_fmu("m", gemseo_dir / "ramp.fmu", step_size=0.0001)
    assert s.check().drives["m"].substeps == 20  # 0.002 / 0.0001 is 19.999999999999996 in floating point
