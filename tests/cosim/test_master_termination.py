"""FMUs that end the simulation early (Stair test model, FMI 2 and 3, co-simulation and model
exchange), a discard without termination, state events of a model-exchange bouncing ball, and the
x = cos(x) loop -- through the master and `flexlink run`."""

from __future__ import annotations

import json
import math

import fmpy
import numpy as np
import pytest

from cosim.errors import StepError
from cosim.master import Master
from cosim.recording import load_run
from cosim.system import System
from flexlink.cli import main

pytest.importorskip("fmus")

CASES = [(fmi, iface) for fmi in (2, 3) for iface in ("co-simulation", "model-exchange")]
pytestmark = pytest.mark.usefixtures("both_engines")  # every test on the kernel and the Python path


def _stair(test_fmu, fmi: int, interface: str, **start) -> System:
    s = System("stair", 0.1, 10.0).add_fmu("s", test_fmu("Stair", fmi), interface=interface, start=start)
    return s.record("s.counter", "s.y")


@pytest.mark.parametrize("fmi,interface", CASES)
def test_termination_ends_the_run_cleanly_at_the_time_reached(tmp_path, test_fmu, fmi, interface, both_engines):
    with Master(_stair(test_fmu, fmi, interface)) as m:
        r = m.run(out_dir=tmp_path / "run")
    assert r.metadata["master"]["engine"] == both_engines
    assert r.complete and r.termination["instance"] == "s"
    assert r.termination["time"] == pytest.approx(8.8, abs=1e-9)
    assert r.time[-1] == pytest.approx(8.8, abs=1e-9) and len(r.time) == 89
    assert r["s.counter"][-1] == 8 and r["s.y"][-1] == 4.0
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["termination"] == r.termination and meta["stopped_at"] == pytest.approx(8.8)
    assert meta["complete"] is True and "failure" not in meta
    expected = {(2, "co-simulation"): "fmi2DoStep returned fmi2Discard with fmi2Terminated",
                (3, "co-simulation"): "fmi3DoStep returned terminateSimulation",
                (2, "model-exchange"): "terminateSimulation from fmi2NewDiscreteStates",
                (3, "model-exchange"): "terminateSimulation from fmi3UpdateDiscreteStates"}[(fmi, interface)]
    assert expected in r.termination["reason"]


@pytest.mark.parametrize("fmi,interface", CASES)
def test_terminating_fmu_like_simulate_fmu(test_fmu, fmi, interface):
    with Master(_stair(test_fmu, fmi, interface)) as m:
        r = m.run()
    fmi_type = "CoSimulation" if interface == "co-simulation" else "ModelExchange"
    ref = fmpy.simulate_fmu(str(test_fmu("Stair", fmi)), fmi_type=fmi_type, stop_time=10.0, output_interval=0.1,
                            output=["counter", "y"], record_events=False)
    if interface == "co-simulation":
        # fmpy records the time the FMU reached, as we do
        assert np.array_equal(r.time, ref["time"]) and np.array_equal(r["s.counter"], ref["counter"])
    else:
        # fmpy's ME loop stops before it records the event time 8.8; the points before it agree
        assert ref["time"][-1] == pytest.approx(8.7) and len(ref) == len(r.time) - 1
        assert np.array_equal(r["s.counter"][:-1], ref["counter"]) and np.array_equal(r["s.y"][:-1], ref["y"])


def test_the_other_fmus_finish_the_step_of_the_termination(test_fmu):
    """Stair drives a Gain; the last row (t = 8.8) holds the Gain's output of the Stair's last value."""
    s = _stair(test_fmu, 2, "co-simulation")
    s.add_fmu("g", test_fmu("Gain", 2), start={"k": 10.0, "b": 1.0}).connect("s.y", "g.u").record("g.y")
    with Master(s) as m:
        r = m.run()
    assert r.time[-1] == pytest.approx(8.8) and r["g.y"][-1] == 41.0
    np.testing.assert_array_equal(r["g.y"], 10.0 * r["s.y"] + 1.0)


def test_discard_without_termination_is_an_error_with_the_fmu_message(tmp_path, test_fmu):
    s = _stair(test_fmu, 2, "co-simulation", discard_time=2.05, terminate_time=-1.0)
    with Master(s) as m, pytest.raises(StepError, match=r"FMU instance 's' returned discard from fmi2DoStep at "
                                                         r"t = 2 s \(step 20\)") as info:
        m.run(out_dir=tmp_path / "run")
    assert info.value.status == 2 and info.value.result.time[-1] == pytest.approx(2.0)
    assert json.loads((tmp_path / "run" / "run.json").read_text())["complete"] is False


def test_flexlink_run_prints_one_line_and_exits_0(tmp_path, test_fmu, capsys):
    out = tmp_path / "run"
    assert main(["run", str(test_fmu("Stair", 3)), "--step-size", "0.1", "--no-plot", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("stopped at")]
    assert lines == [f"stopped at t = 8.8 s: FMU instance 'Stair' asked to end the simulation (fmi3DoStep returned "
                     f"terminateSimulation = fmi3True); results up to there are in {out}"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"]["time"] == pytest.approx(8.8) and summary["complete"]
    assert load_run(out).time[-1] == pytest.approx(8.8)


# -- state events in model exchange -----------------------------------------------------------------
@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("solver", ["cvode", "euler"])
def test_bouncing_ball_impacts(test_fmu, fmi, solver):
    """Impact times of a ball dropped from h0 = 1 m (g = 9.81, e = 0.7): t1 = sqrt(2 h0 / g), then
    2 e^k v1 / g apart. CVode locates the events with its root finder (rtol 1e-10 here), Euler by
    bisection on its linear step (1e-10 s), but Euler's trajectory itself is first order."""
    h = 1e-3
    options = {"rtol": 1e-10} if solver == "cvode" else {"step_size": h / 10}
    s = System("ball", h, 1.5).add_fmu("b", test_fmu("BouncingBall", fmi), interface="model-exchange",
                                        solver=solver, **options).record("b.h", "b.v")
    with Master(s) as m:
        r = m.run()
    g, e = 9.81, 0.7
    t1 = math.sqrt(2 / g)
    impacts = [t1, t1 + 2 * e * g * t1 / g]
    events = r.metadata["fmus"]["b"]["solver"]["n_state_events"]
    assert events == 2  # t1 = 0.4515 s, t2 = 1.0836 s; the third impact is at 1.526 s
    # the height at the communication points after an impact: v = -e v1 at the impact, then free flight
    k = int(round(1.2 / h))
    t = r.time[k]
    v2 = e * e * g * t1  # upward speed after the second impact
    height = v2 * (t - impacts[1]) - 0.5 * g * (t - impacts[1]) ** 2
    tol = 1e-6 if solver == "cvode" else 5e-3
    assert r["b.h"][k] == pytest.approx(height, abs=tol)
    floor = -1e-9 if solver == "cvode" else -1e-3  # located impacts: the ball never sinks into the floor
    assert np.all(r["b.h"] >= floor)


def test_bouncing_ball_model_exchange_like_simulate_fmu(test_fmu):
    path = test_fmu("BouncingBall", 2)
    s = System("ball", 1e-2, 2.0).add_fmu("b", path, interface="model-exchange", rtol=1e-10).record("b.h")
    with Master(s) as m:
        r = m.run()
    ref = fmpy.simulate_fmu(str(path), fmi_type="ModelExchange", relative_tolerance=1e-10, stop_time=2.0,
                            output_interval=1e-2, record_events=False, output=["h"])
    assert np.max(np.abs(r["b.h"] - ref["h"])) <= 1e-6 * np.max(np.abs(ref["h"]))


# -- the loop only iteration solves ---------------------------------------------------------------------
@pytest.mark.parametrize("fmi", [2, 3])
def test_cosine_loop_solves_x_equals_cos_x(tmp_path, test_fmu, fmi):
    s = System("cos", 0.01, 0.1, loops="solve")
    s.add_fmu("c", test_fmu("Cosine", fmi)).add_fmu("g", test_fmu("Gain", fmi))
    s.connect("c.y", "g.u").connect("g.y", "c.u").record("c.y", "g.y", "c.u")
    with Master(s) as m:
        r = m.run(out_dir=tmp_path / "run")
    x = r["c.u"]
    np.testing.assert_allclose(x, 0.7390851332151607, rtol=1e-10)
    np.testing.assert_allclose(r["c.y"], np.cos(x), rtol=1e-10)
    (loop,) = json.loads((tmp_path / "run" / "run.json").read_text())["algebraic_loops"]
    assert loop["members"] == ["c", "g"] or loop["members"] == ["g", "c"]
    assert loop["iterations"] > 0
