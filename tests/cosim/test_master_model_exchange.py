"""Model-exchange FMUs inside the master: third-party OpenModelica FMUs (gemseo-fmu) against
fmpy.simulate_fmu, coupled ME systems, ME inside the robot loop, TOML keys and their errors."""

from __future__ import annotations

import json
import re

import fmpy
import numpy as np
import pytest

from cosim.builtin import builtin_system
from cosim.errors import SystemDefinitionError
from cosim.master import Master
from cosim.system import System
from cosim.system_toml import dump_system, load_system

pytestmark = pytest.mark.usefixtures("both_engines")  # every test on the kernel and the Python path


def _ours(path, outputs, h, t1, **options):
    s = System("me", h, t1).add_fmu("m", path, interface="model-exchange", **options)
    s.record(*[f"m.{o}" for o in outputs])
    with Master(s, fmu_logging=False) as m:
        r = m.run()
    return r, np.column_stack([r[f"m.{o}"] for o in outputs])


def _fmpy(path, outputs, h, t1, **kw):
    ref = fmpy.simulate_fmu(str(path), fmi_type="ModelExchange", stop_time=t1, output_interval=h,
                            record_events=False, output=outputs, **kw)
    return ref, np.column_stack([ref[o] for o in outputs])


def _rel(a, b):
    """Relative error of each signal in the max norm (worst signal)."""
    return float(np.max(np.max(np.abs(a - b), axis=0) / np.max(np.abs(b), axis=0)))


def test_cvode_in_the_master_matches_simulate_fmu(gemseo_dir):
    # the acceptance: relative 1e-6 at rtol 1e-8 (measured 5.1e-7); 1e-6 also at rtol 1e-10
    path = gemseo_dir / "Mass_Damper.fmu"
    for rtol in (1e-8, 1e-10):
        r, ours = _ours(path, ["y"], 1e-3, 1.0, rtol=rtol)
        ref, theirs = _fmpy(path, ["y"], 1e-3, 1.0, relative_tolerance=rtol)
        np.testing.assert_allclose(r.time, ref["time"], rtol=0, atol=1e-12)
        assert _rel(ours, theirs) <= 1e-6, rtol
        assert np.ptp(ours) > 1e-3  # it oscillates
    meta = r.metadata["fmus"]["m"]
    assert meta["interface"] == "model-exchange" and meta["solver"]["solver"] == "cvode"
    assert meta["solver"]["method"] == "bdf" and meta["solver"]["n_internal_steps"] >= 1000


def test_euler_in_the_master_is_bit_identical_to_simulate_fmu(gemseo_dir):
    path = gemseo_dir / "Mass_Damper.fmu"
    _, ours = _ours(path, ["y"], 1e-3, 0.5, solver="euler")
    _, theirs = _fmpy(path, ["y"], 1e-3, 0.5, solver="Euler", step_size=1e-3)
    assert np.array_equal(ours, theirs)


def test_adams_agrees_with_bdf(gemseo_dir):
    path = gemseo_dir / "MassSpringSystem.fmu"
    _, bdf = _ours(path, ["x1", "v2"], 1e-2, 5.0, rtol=1e-10)
    _, adams = _ours(path, ["x1", "v2"], 1e-2, 5.0, rtol=1e-10, method="adams")
    assert _rel(adams, bdf) <= 1e-6


def test_model_exchange_only_fmu_runs_without_saying_interface(tmp_path, gemseo_dir, fmu_surgery):
    rewrite, _ = fmu_surgery
    me = rewrite(gemseo_dir / "Mass_Damper.fmu", tmp_path / "md_me.fmu",
                 xml=lambda t: re.sub(r"<CoSimulation.*?</CoSimulation>", "", t, flags=re.S))
    s = System("me", 1e-3, 0.2).add_fmu("m", me).record("m.y")
    with Master(s, fmu_logging=False) as m:
        r = m.run()
    assert r.metadata["fmus"]["m"]["interface"] == "model-exchange"
    _, theirs = _fmpy(gemseo_dir / "Mass_Damper.fmu", ["y"], 1e-3, 0.2, relative_tolerance=1e-6)
    assert _rel(r["m.y"][:, None], theirs) <= 1e-4  # default rtol 1e-6 on both sides


@pytest.mark.parametrize("interface", ["model-exchange", "co-simulation"])
def test_coupled_subsystems_converge_at_first_order(gemseo_dir, interface):
    """Two coupled halves of a mass-spring chain approach the monolithic solution as O(h), the order
    of a zero-order-hold coupling (error ratio 2 when h halves)."""
    ref = fmpy.simulate_fmu(str(gemseo_dir / "MassSpringSystem.fmu"), fmi_type="ModelExchange", stop_time=2.0,
                            output_interval=1 / 64, relative_tolerance=1e-12, record_events=False,
                            output=["x1", "x2"])
    errors = []
    for n in (1, 2, 4):
        opts = {"interface": interface}
        if interface == "model-exchange":
            opts["rtol"] = 1e-10
        s = System("chain", 1 / (64 * n), 2.0, record_every=n)
        s.add_fmu("a", gemseo_dir / "MassSpringSubSystem1.fmu", **opts)
        s.add_fmu("b", gemseo_dir / "MassSpringSubSystem2.fmu", **opts)
        s.connect("a.x1", "b.x1").connect("b.x2", "a.x2").record("a.x1", "b.x2")
        with Master(s, fmu_logging=False) as m:
            r = m.run()
        errors.append(max(np.max(np.abs(r["a.x1"] - ref["x1"])), np.max(np.abs(r["b.x2"] - ref["x2"]))))
    ratios = [errors[i] / errors[i + 1] for i in range(len(errors) - 1)]
    assert all(1.8 <= q <= 2.2 for q in ratios), (errors, ratios)


def test_model_exchange_ramp_in_the_robot_loop_equals_co_simulation(gemseo_dir):
    """An OpenModelica ramp (two time events at its kinks) run as ME injects a torque-sensor drift
    into the closed loop; it gives the same loop as the same FMU run as CS."""
    from cosim.port import PDPort

    runs = {}
    for interface in ("co-simulation", "model-exchange"):
        s = builtin_system("flexlink2dof")
        s.settings.stop_time = 1.5
        s.add_fmu("drift", gemseo_dir / "ramp.fmu", interface=interface,
                  start={"ramp.height": 0.02, "ramp.duration": 0.5, "ramp.startTime": 0.25})
        s.add_fmu("mix", gemseo_dir / "add.fmu")
        s.connect("sg1.Gamma_meas", "mix.u1").connect("drift.out", "mix.u2")
        s.measured["Gamma1"] = "mix.y"
        s.record("drift.out")
        port = PDPort(["theta1", "theta2"], ["q1", "q2"], list(s.measured), kp=[20.0, 20.0], kd=[1.0, 1.0],
                      theta_ref=[0.3, 0.39], sample_time=0.002)
        with Master(s) as m:
            runs[interface] = m.run(port)
    cs, me = runs["co-simulation"], runs["model-exchange"]
    assert me["drift.out"][-1] == pytest.approx(0.02, abs=1e-9)
    np.testing.assert_allclose(me["drift.out"], cs["drift.out"], atol=1e-9)
    np.testing.assert_allclose(me["plant.phi1"], cs["plant.phi1"], atol=1e-9)
    assert me.metadata["fmus"]["drift"]["solver"]["n_time_events"] + \
        me.metadata["fmus"]["drift"]["solver"]["n_state_events"] >= 2


def test_toml_keys_round_trip(tmp_path, gemseo_dir):
    path = tmp_path / "sys.toml"
    path.write_text(f"""
[system]
name = "md"
step_size = 0.001
stop_time = 0.1
loops = "solve"
loop_tolerance = 1e-9
[fmus.md]
fmu = "{gemseo_dir / 'Mass_Damper.fmu'}"
interface = "model-exchange"
solver = "cvode"
method = "adams"
rtol = 1e-7
atol = 1e-9
[recording]
variables = ["md.y"]
""")
    system = load_system(path)
    assert system.components["md"].options == {"interface": "model-exchange", "solver": "cvode",
                                                 "method": "adams", "rtol": 1e-7, "atol": 1e-9}
    again = load_system(dump_system(system, tmp_path / "again.toml"))
    assert again.components["md"].options == system.components["md"].options
    assert again.settings.loops == "solve" and again.settings.loop_tolerance == 1e-9
    with Master(again, fmu_logging=False) as m:
        r = m.run(out_dir=tmp_path / "run")
    solver = json.loads((tmp_path / "run" / "run.json").read_text())["fmus"]["md"]["solver"]
    assert (solver["method"], solver["rtol"], solver["atol"]) == ("adams", 1e-7, 1e-9)
    assert np.all(np.isfinite(r["md.y"]))


@pytest.mark.parametrize("name,options,match", [
    ("FMU3Model.fmu", {"interface": "model-exchange"},
     "instance 'm': FMU3Model.fmu has no usable model-exchange interface \\(it offers co-simulation\\)"),
    ("ramp.fmu", {"interface": "exchange"}, "interface = 'exchange' unknown"),
    ("ramp.fmu", {"solver": "cvode"}, "solver applies to model-exchange instances only"),
    ("ramp.fmu", {"rtol": 1e-6, "method": "bdf"}, "method, rtol apply to model-exchange instances only"),
    ("ramp.fmu", {"interface": "model-exchange", "solver": "rk4"}, "solver = 'rk4' must be one of 'cvode', 'euler'"),
    ("ramp.fmu", {"interface": "model-exchange", "solver": "euler", "rtol": 1e-6}, "rtol applies to solver"),
    ("ramp.fmu", {"interface": "model-exchange", "method": "gear"}, "method = 'gear' must be one of 'bdf', 'adams'"),
    ("ramp.fmu", {"interface": "model-exchange", "rtol": 2.0}, "instance 'm': rtol = 2.0 must be < 1"),
    ("ramp.fmu", {"interface": "model-exchange", "step_size": 0.001}, "CVode chooses its own steps"),
    ("ramp.fmu", {"interface": "model-exchange", "solver": "euler", "step_size": 0.003},
     "step_size = 0.003 does not divide the communication step 0.01"),
])
def test_bad_driving_options(gemseo_dir, name, options, match):
    s = System("bad", 0.01, 1.0).add_fmu("m", gemseo_dir / name, **options)
    with pytest.raises(SystemDefinitionError, match=match):
        s.check()


def test_unknown_option_in_python_and_toml(tmp_path, gemseo_dir):
    with pytest.raises(SystemDefinitionError, match="instance 'm': unknown option 'solvr'"):
        System("bad", 0.01, 1.0).add_fmu("m", gemseo_dir / "ramp.fmu", solvr="cvode")
    path = tmp_path / "bad.toml"
    path.write_text(f"[system]\nname='b'\nstep_size=0.01\nstop_time=1\n[fmus.m]\nfmu='{gemseo_dir / 'ramp.fmu'}'\n"
                    "solvr='cvode'\n")
    with pytest.raises(SystemDefinitionError, match="unknown key 'solvr' in \\[fmus.m\\] \\(did you mean 'solver'\\?\\); allowed: atol, fmi, fmu"):
        load_system(path)


def _stair_into_threshold(test_fmu, fmi: int, algorithm: str, **options) -> System:
    """Stair (y steps 0.5 -> 1.0 at t = 2) drives Threshold (level = u > 0.75, x' = level)."""
    s = System("threshold", 0.125, 3.0, algorithm=algorithm)
    s.add_fmu("s", test_fmu("Stair", fmi), start={"terminate_time": -1.0})
    s.add_fmu("t", test_fmu("Threshold", fmi), **options)
    return s.connect("s.y", "t.u").record("t.x", "t.level")


@pytest.mark.parametrize("fmi", [2, 3])
def test_input_step_across_an_indicator_is_a_state_event_at_the_communication_point(test_fmu, fmi):
    """A continuous input that jumps across the threshold changes the sign of the indicator
    z = u - threshold at the communication point t = 2 itself (Jacobi: the new input holds from
    t = 2). The master must restart the integrator there and handle the event at t = 2, so
    x' = level integrates to x(3) = 1 exactly: Euler integrates x' = const without error, so any
    error is the event time's (an event found only inside the next step by bisection lands
    ~1e-10 s late); CVode to its tolerance. Co-simulation of the same model is the reference."""
    with Master(_stair_into_threshold(test_fmu, fmi, "jacobi")) as m:
        cs = m.run()
    assert cs["t.x"][-1] == 1.0
    for solver, tol in (("euler", 1e-13), ("cvode", 1e-9)):
        with Master(_stair_into_threshold(test_fmu, fmi, "jacobi", interface="model-exchange", solver=solver)) as m:
            r = m.run()
        assert abs(r["t.x"][-1] - 1.0) <= tol, (solver, r["t.x"][-1])
        np.testing.assert_array_equal(r["t.level"], cs["t.level"])
        stats = r.metadata["fmus"]["t"]["solver"]
        assert stats["n_state_events"] == 1 and stats["n_input_events"] == 0, stats


def test_gauss_seidel_feeds_the_input_step_one_communication_step_earlier(test_fmu):
    """Gauss-Seidel sets t.u from s's output at the *end* of s's step, so the step reaches the
    comparator on [1.875, 2]: x(3) = 1.125, the same in co-simulation and model exchange."""
    with Master(_stair_into_threshold(test_fmu, 2, "gauss-seidel")) as m:
        cs = m.run()
    with Master(_stair_into_threshold(test_fmu, 2, "gauss-seidel", interface="model-exchange",
                                      solver="euler")) as m:
        me = m.run()
    assert cs["t.x"][-1] == 1.125 and abs(me["t.x"][-1] - 1.125) <= 1e-13
