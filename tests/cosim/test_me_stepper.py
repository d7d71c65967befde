"""Model-exchange FMUs as co-simulation components (cosim.model_exchange, me_cvode, me_euler).

Two kinds of models:

* the third-party OpenModelica FMI 2.0 FMUs of the gemseo-fmu wheel (ME + CS), compared with
  ``fmpy.simulate_fmu(..., fmi_type="ModelExchange")`` on the same FMU;
* `FakeModel`: a model-exchange FMU written in Python behind fmpy's raw-function interface
  (``component`` + ``_functions``, FMI 2 or FMI 3 flavour), whose derivative, event indicators and
  event behaviour are known exactly -- events, termination and failures without any C FMU.

Agreement measured with fmpy 0.3.32 / SUNDIALS 7.5 (relative error of each signal in the max norm,
||ours - fmpy|| / ||fmpy||):

* Mass_Damper, h = 1 ms over 1 s: CVode BDF at rtol 1e-8 vs fmpy CVode rtol 1e-8: 5.1e-7; at rtol
  1e-10: 1.0e-8.
* MassSpringSystem, h = 10 ms over 10 s: at rtol 1e-8 2.1e-6 -- the issue's 1e-6 DOES NOT HOLD there
  because fmpy's own solution is 1.8e-6 from the converged (rtol 1e-12) one while ours is 1.0e-7
  from it (fmpy lets CVODE step up to T/50 and interpolates; ours stops at every communication
  point); at rtol 1e-10: 2.4e-8.
* Euler at euler_step = h vs fmpy's Euler (step_size = h): identical (0.0) on both.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Model  # noqa: E402

from cosim.model_exchange import MeOutcome, MeSolverSettings, ModelExchangeStepper  # noqa: E402
from me_fake_model import run_grid  # noqa: E402

RAMP = {"ramp.startTime": 0.25, "ramp.duration": 0.5, "ramp.height": 2.0}


# -- helpers: real FMUs --------------------------------------------------------------------------


class RealModel:
    """An OpenModelica FMI 2.0 FMU instantiated as model exchange with fmpy, as the master does."""

    def __init__(self, path: Path, starts: dict[str, float] | None = None, t0: float = 0.0,
                 t1: float = 1.0) -> None:
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = FMU2Model(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.modelExchange.modelIdentifier, instanceName="inst")
        self.fmu.instantiate(loggingOn=False)
        self.fmu.setupExperiment(startTime=t0, stopTime=t1)
        for name, value in (starts or {}).items():
            self.fmu.setReal([self.vr[name]], [value])
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def get(self, names: list[str]) -> list[float]:
        return self.fmu.getReal([self.vr[n] for n in names])

    def set(self, name: str, value: float) -> None:
        self.fmu.setReal([self.vr[name]], [value])

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def drive(path: Path, outputs: list[str], settings: MeSolverSettings, h: float, t1: float,
          starts: dict[str, float] | None = None,
          inputs: Callable[[float], dict[str, float]] | None = None) -> tuple[np.ndarray, MeOutcome, dict]:
    """Run one instance over t_k = k h, reading ``outputs`` at every point; ``inputs(t_k)`` gives the
    (continuous) input values held over [t_k, t_k+1)."""
    model = RealModel(path, starts, t1=t1)
    stepper = ModelExchangeStepper("inst", model.fmu, model.md, settings)
    try:
        out = stepper.start(0.0)
        n = int(round(t1 / h))
        rows = [model.get(outputs)]
        held: dict[str, float] = {}
        for k in range(n):
            t = k * h
            if inputs is not None:
                changed = False
                for name, value in inputs(t).items():
                    if held.get(name) != value:
                        model.set(name, value)
                        held[name] = value
                        changed = True
                if changed:
                    stepper.mark_inputs_changed()
            out = stepper.advance(t, (k + 1) * h)
            assert out.time == (k + 1) * h
            rows.append(model.get(outputs))
        stats = {"steps": stepper.n_internal_steps, "rhs": stepper.n_rhs_evaluations}
    finally:
        stepper.close()
        model.close()
    return np.array(rows), out, stats


def reference(path: Path, outputs: list[str], h: float, t1: float, solver: str = "CVode",
              rtol: float = 1e-8, starts: dict[str, float] | None = None, inputs: np.ndarray | None = None
              ) -> np.ndarray:
    res = fmpy.simulate_fmu(
        str(path), fmi_type="ModelExchange", solver=solver, relative_tolerance=rtol, output_interval=h,
        step_size=h if solver == "Euler" else None, stop_time=t1, record_events=False,
        start_values=starts or {}, input=inputs, output=outputs,
    )
    assert np.allclose(res["time"], np.arange(len(res)) * h)
    return np.column_stack([res[o] for o in outputs])


def rel_err(y: np.ndarray, ref: np.ndarray) -> float:
    """Relative error of each signal in the max norm, ||y - ref|| / ||ref|| (worst signal)."""
    return float(np.max(np.max(np.abs(y - ref), axis=0) / np.max(np.abs(ref), axis=0)))


@pytest.fixture(scope="module")
def fmus(gemseo_dir: Path) -> Path:
    return gemseo_dir


# -- helpers: the fake FMU -----------------------------------------------------------------------


SOLVERS = [pytest.param({"solver": "cvode"}, id="cvode"), pytest.param({"solver": "euler"}, id="euler")]
FMI = [pytest.param(2, id="fmi2"), pytest.param(3, id="fmi3")]


# -- third-party FMUs vs fmpy --------------------------------------------------------------------


# The acceptance: "ME within the solver's tolerance (relative 1e-6 at rtol 1e-8)".
@pytest.mark.parametrize(("name", "outputs", "h", "t1", "limit"), [
    ("Mass_Damper.fmu", ["y"], 1e-3, 1.0, 1e-6),
    pytest.param("MassSpringSystem.fmu", ["x1", "x2", "v1", "v2"], 1e-2, 10.0, 1e-6, marks=pytest.mark.xfail(
        strict=True, reason="DOES NOT HOLD at rtol 1e-8: ours vs fmpy 2.1e-6, because fmpy's own solution is "
        "1.8e-6 from the converged (rtol 1e-12) one (it lets CVODE step over T/50 and interpolates); ours is "
        "within 1e-7 of it, see test_cvode_mass_spring_system_converges_to_fmpy")),
])
def test_cvode_bdf_and_adams_match_fmpy_at_rtol_1e_8(fmus: Path, name: str, outputs: list[str], h: float,
                                                      t1: float, limit: float) -> None:
    ref = reference(fmus / name, outputs, h, t1, rtol=1e-8)
    bdf, out, stats = drive(fmus / name, outputs, MeSolverSettings(rtol=1e-8), h, t1)
    assert out.n_state_events == out.n_time_events == 0
    assert stats["steps"] >= int(round(t1 / h)) and stats["rhs"] >= stats["steps"]
    assert rel_err(bdf, ref) < limit
    adams, _, _ = drive(fmus / name, outputs, MeSolverSettings(rtol=1e-8, method="adams"), h, t1)
    assert rel_err(adams, ref) < limit


def test_cvode_matches_fmpy_to_1e_6_at_rtol_1e_10(fmus: Path) -> None:
    ref = reference(fmus / "Mass_Damper.fmu", ["y"], 1e-3, 1.0, rtol=1e-10)
    for method in ("bdf", "adams"):
        y, _, _ = drive(fmus / "Mass_Damper.fmu", ["y"], MeSolverSettings(rtol=1e-10, method=method), 1e-3, 1.0)
        assert rel_err(y, ref) < 1e-6, method  # measured: BDF 1.7e-8, Adams 3.9e-8


def test_cvode_mass_spring_system_converges_to_fmpy(fmus: Path) -> None:
    path, outs, h, t1 = fmus / "MassSpringSystem.fmu", ["x1", "x2", "v1", "v2"], 1e-2, 10.0
    converged = reference(path, outs, h, t1, rtol=1e-12)
    tight, _, _ = drive(path, outs, MeSolverSettings(rtol=1e-12, atol=1e-14), h, t1)
    assert np.max(np.abs(tight - converged)) < 1e-8  # measured 1.1e-9
    assert rel_err(tight, converged) < 1e-6
    y, _, _ = drive(path, outs, MeSolverSettings(rtol=1e-8), h, t1)
    assert np.max(np.abs(y - converged)) < 1e-6      # measured 1.0e-7 (fmpy's own at rtol 1e-8: 1.8e-6)
    adams, _, _ = drive(path, outs, MeSolverSettings(rtol=1e-8, method="adams"), h, t1)
    assert np.max(np.abs(adams - converged)) < 1e-6


@pytest.mark.parametrize(("name", "outputs", "h", "t1"), [
    ("Mass_Damper.fmu", ["y"], 1e-3, 1.0),
    ("MassSpringSystem.fmu", ["x1", "x2", "v1", "v2"], 1e-2, 2.0),
])
def test_euler_is_fmpy_euler(fmus: Path, name: str, outputs: list[str], h: float, t1: float) -> None:
    ref = reference(fmus / name, outputs, h, t1, solver="Euler")
    y, _, stats = drive(fmus / name, outputs, MeSolverSettings(solver="euler"), h, t1)
    assert stats["steps"] == stats["rhs"] == int(round(t1 / h))
    assert np.max(np.abs(y - ref)) <= 1e-12 * max(1.0, float(np.max(np.abs(ref))))  # measured: 0.0


def test_euler_substeps(fmus: Path) -> None:
    """euler_step = h / 4 is fmpy's Euler at step h / 4, read every 4th point."""
    h = 4e-3
    ref = reference(fmus / "Mass_Damper.fmu", ["y"], h / 4, 1.0, solver="Euler")[::4]
    y, _, stats = drive(fmus / "Mass_Damper.fmu", ["y"], MeSolverSettings(solver="euler", euler_step=h / 4), h, 1.0)
    assert stats["steps"] == 4 * 250
    assert np.max(np.abs(y - ref)) < 1e-12


@pytest.mark.parametrize("settings", SOLVERS)
def test_ramp_kinks_are_events(fmus: Path, settings: dict) -> None:
    """ramp.fmu (0 states, 2 event indicators): its kinks at 0.25 s and 0.75 s lie inside the 0.1 s
    intervals; OpenModelica freezes relations between events, so the values are right only if both
    state events are found."""
    y, out, _ = drive(fmus / "ramp.fmu", ["out"], MeSolverSettings(**settings), 0.1, 1.0, starts=RAMP)
    t = np.arange(11) * 0.1
    exact = np.clip((t - 0.25) / 0.5, 0.0, 1.0) * 2.0
    assert np.max(np.abs(y[:, 0] - exact)) < 1e-9
    assert out.n_state_events == 2
    ref = reference(fmus / "ramp.fmu", ["out"], 0.1, 1.0, starts=RAMP)
    assert np.max(np.abs(y - ref)) < 1e-9


def test_add_without_states_follows_its_inputs(fmus: Path) -> None:
    """add.fmu: no states, no event indicators (CVode integrates its dummy state)."""
    for solver in ("cvode", "euler"):
        y, _, _ = drive(fmus / "add.fmu", ["y"], MeSolverSettings(solver=solver), 0.1, 0.5,
                        inputs=lambda t: {"u1": round(10 * t), "u2": 0.5})
        expected = [0.0] + [round(10 * k * 0.1) + 0.5 for k in range(5)]
        assert np.allclose(y[:, 0], expected, atol=1e-12, rtol=0), solver


def test_input_changes_match_fmpy_input_events(fmus: Path) -> None:
    """Mass_Damper's force f set at communication points (mark_inputs_changed) == fmpy with an
    input table whose duplicated time points make the same steps input events."""
    levels = [(0.0, 0.0), (0.2, 5.0), (0.5, -3.0), (0.7, 1.5)]

    def f(t: float) -> float:
        value = 0.0
        for start, v in levels:
            if t >= start - 1e-12:
                value = v
        return value

    rows = []
    for i, (start, v) in enumerate(levels):
        end = levels[i + 1][0] if i + 1 < len(levels) else 1.0
        rows += [(start, v), (end, v)]
    table = np.array(rows, dtype=[("time", np.float64), ("f", np.float64)])
    ref = reference(fmus / "Mass_Damper.fmu", ["y"], 1e-2, 1.0, rtol=1e-10, inputs=table)
    y, _, _ = drive(fmus / "Mass_Damper.fmu", ["y"], MeSolverSettings(rtol=1e-10), 1e-2, 1.0,
                    inputs=lambda t: {"f": f(t)})
    assert rel_err(y, ref) < 1e-6
    # and the input really acts: without it the result differs
    free, _, _ = drive(fmus / "Mass_Damper.fmu", ["y"], MeSolverSettings(rtol=1e-10), 1e-2, 1.0)
    assert rel_err(free, ref) > 1e-4  # f / c = 5e-4 m: small, but 1000x the agreement
    # Euler restarts from the same points: it matches fmpy's Euler with the same table
    ref_e = reference(fmus / "Mass_Damper.fmu", ["y"], 1e-2, 1.0, solver="Euler", inputs=table)
    y_e, _, _ = drive(fmus / "Mass_Damper.fmu", ["y"], MeSolverSettings(solver="euler"), 1e-2, 1.0,
                      inputs=lambda t: {"f": f(t)})
    assert np.max(np.abs(y_e - ref_e)) < 1e-12


def test_reset_and_start_again_repeat_the_run(fmus: Path) -> None:
    model = RealModel(fmus / "Mass_Damper.fmu")
    stepper = ModelExchangeStepper("inst", model.fmu, model.md, MeSolverSettings(rtol=1e-8))
    try:
        results = []
        for _ in range(2):
            stepper.start(0.0)
            run_grid(stepper, 1e-3, 0.1)
            results.append(model.get(["y"])[0])
            steps = stepper.n_internal_steps
            stepper.reset()
            assert stepper.n_internal_steps == 0
            model.fmu.reset()
            model.fmu.setupExperiment(startTime=0.0, stopTime=1.0)
            model.fmu.enterInitializationMode()
            model.fmu.exitInitializationMode()
        assert results[0] == results[1] and steps > 0
    finally:
        stepper.close()
        stepper.close()  # idempotent
        model.close()


# -- events with the fake FMU --------------------------------------------------------------------


