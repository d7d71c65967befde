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

import math
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Model  # noqa: E402

from cosim.errors import CosimError, SystemDefinitionError  # noqa: E402
from cosim.instance import CallFailed  # noqa: E402
from cosim.model_exchange import MeOutcome, MeSolverSettings, ModelExchangeStepper  # noqa: E402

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


class FakeModel:
    """A model-exchange FMU in Python behind fmpy's raw-function interface.

    Parameters
    ----------
    x0 : states at t = 0.
    der : ``der(t, x, model) -> list`` (may read ``model.mode`` / ``model.u``).
    ind : ``ind(t, x, model) -> list`` of event indicators (``nz`` of them).
    on_update : called at every NewDiscreteStates / UpdateDiscreteStates with the model; may set
        ``mode``, ``x``, ``next_event`` (None = undefined), ``terminate``, ``more`` (another
        iteration needed), ``values_changed``.
    cis : ``cis(model) -> bool`` enterEventMode of completedIntegratorStep (None: never; and
        ``needs_cis=False`` declares completedIntegratorStepNotNeeded).
    """

    def __init__(self, fmi: int = 2, x0: tuple[float, ...] = (1.0,), der=None, ind=None, nz: int = 0,
                 on_update=None, cis=None, needs_cis: bool = True, next_event: float | None = None,
                 dx_status: int = 0) -> None:
        self.fmi = fmi
        self.t = 0.0
        self.x = list(x0)
        self.mode = 0
        self.u = 0.0
        self.der = der or (lambda t, x, m: [0.0] * len(x))
        self.ind = ind or (lambda t, x, m: [])
        self.on_update = on_update
        self.cis_fn = cis
        self.next_event = next_event
        self.terminate = False
        self.more = False
        self.values_changed = False
        self.dx_status = dx_status
        self.in_event_mode = True  # after exitInitializationMode
        self.event_times: list[float] = []
        self.n_updates = 0
        self.n_cis = 0
        self.n_dx = 0
        self.component = 4711
        p = f"fmi{fmi}"
        self._functions: dict[str, Callable[..., int]] = {
            f"{p}SetTime": self._set_time,
            f"{p}SetContinuousStates": self._set_x,
            f"{p}GetContinuousStates": self._get_x,
            ("fmi2GetDerivatives" if fmi == 2 else "fmi3GetContinuousStateDerivatives"): self._get_dx,
            f"{p}GetEventIndicators": self._get_z,
            f"{p}GetNominalsOfContinuousStates": self._get_nominals,
            f"{p}EnterEventMode": self._enter_event,
            f"{p}EnterContinuousTimeMode": self._enter_ct,
            f"{p}CompletedIntegratorStep": self._cis,
            ("fmi2NewDiscreteStates" if fmi == 2 else "fmi3UpdateDiscreteStates"): (
                self._new_discrete_states2 if fmi == 2 else self._update_discrete_states3),
        }
        self.md = SimpleNamespace(
            numberOfContinuousStates=len(x0), numberOfEventIndicators=nz,
            modelExchange=SimpleNamespace(needsCompletedIntegratorStep=needs_cis),
        )

    # raw FMI functions: (component, ...) -> status
    def _set_time(self, c: Any, t: float) -> int:
        self.t = t
        return 0

    def _set_x(self, c: Any, p: Any, n: int) -> int:
        assert not self.in_event_mode
        self.x = [p[i] for i in range(n)]
        return 0

    def _get_x(self, c: Any, p: Any, n: int) -> int:
        for i in range(n):
            p[i] = self.x[i]
        return 0

    def _get_dx(self, c: Any, p: Any, n: int) -> int:
        self.n_dx += 1
        d = self.der(self.t, self.x, self)
        for i in range(n):
            p[i] = d[i]
        return self.dx_status

    def _get_z(self, c: Any, p: Any, n: int) -> int:
        z = self.ind(self.t, self.x, self)
        for i in range(n):
            p[i] = z[i]
        return 0

    def _get_nominals(self, c: Any, p: Any, n: int) -> int:
        for i in range(n):
            p[i] = 1.0
        return 0

    def _enter_event(self, c: Any) -> int:
        assert not self.in_event_mode
        self.in_event_mode = True
        self.event_times.append(self.t)
        return 0

    def _enter_ct(self, c: Any) -> int:
        assert self.in_event_mode
        self.in_event_mode = False
        return 0

    def _update(self) -> None:
        assert self.in_event_mode
        self.n_updates += 1
        self.more = False
        if self.on_update is not None:
            self.on_update(self)

    def _new_discrete_states2(self, c: Any, pinfo: Any) -> int:
        self._update()
        info = pinfo.contents
        info.newDiscreteStatesNeeded = int(self.more)
        info.terminateSimulation = int(self.terminate)
        info.nominalsOfContinuousStatesChanged = 0
        info.valuesOfContinuousStatesChanged = int(self.values_changed)
        info.nextEventTimeDefined = int(self.next_event is not None)
        info.nextEventTime = self.next_event if self.next_event is not None else 0.0
        return 0

    def _update_discrete_states3(self, c: Any, need: Any, term: Any, nom: Any, val: Any, defined: Any,
                                 tnext: Any) -> int:
        self._update()
        need[0] = self.more
        term[0] = self.terminate
        nom[0] = False
        val[0] = self.values_changed
        defined[0] = self.next_event is not None
        tnext[0] = self.next_event if self.next_event is not None else 0.0
        return 0

    def _cis(self, c: Any, no_set: Any, enter: Any, term: Any) -> int:
        assert not self.in_event_mode
        self.n_cis += 1
        enter[0] = bool(self.cis_fn(self)) if self.cis_fn is not None else False
        term[0] = False
        return 0


def fake_stepper(model: FakeModel, **settings: Any) -> ModelExchangeStepper:
    stepper = ModelExchangeStepper("fake", model, model.md, MeSolverSettings(**settings))
    stepper.start(0.0)
    return stepper


def run_grid(stepper: ModelExchangeStepper, h: float, t1: float) -> MeOutcome:
    out = None
    for k in range(int(round(t1 / h))):
        out = stepper.advance(k * h, (k + 1) * h)
        if out.terminated:
            break
    assert out is not None
    return out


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


@pytest.mark.parametrize("fmi", FMI)
@pytest.mark.parametrize("settings", SOLVERS)
def test_state_event_is_located(fmi: int, settings: dict) -> None:
    """x' = -1, x(0) = 1, z = x - 0.25: the crossing is at t = 0.75, inside [0.7, 0.8]."""
    model = FakeModel(fmi, x0=(1.0,), der=lambda t, x, m: [-1.0], ind=lambda t, x, m: [x[0] - 0.25], nz=1)
    stepper = fake_stepper(model, **settings)
    out = run_grid(stepper, 0.1, 1.0)
    assert out.time == 1.0 and out.n_state_events == 1 and not out.terminated
    assert len(model.event_times) == 1
    assert 0.75 - 1e-12 <= model.event_times[0] <= 0.75 + 1e-10
    assert model.x[0] == pytest.approx(0.0, abs=1e-9)
    stepper.close()


def test_euler_bisection_locates_to_1e_10_with_few_evaluations() -> None:
    """A nonlinear indicator of time (no states): z = sin(8 t) crosses at pi/8 = 0.3927 s."""
    model = FakeModel(2, x0=(), ind=lambda t, x, m: [math.sin(8.0 * t) if m.mode == 0 else 1.0], nz=1,
                      on_update=lambda m: setattr(m, "mode", 1) if m.t > 0 else None)
    stepper = fake_stepper(model, solver="euler")
    out = run_grid(stepper, 0.25, 1.0)
    assert out.n_state_events == 1
    assert math.pi / 8 <= model.event_times[0] <= math.pi / 8 + 1e-10
    assert stepper._integ.n_root_evals < 40  # Illinois, not 30+ bisections
    stepper.close()


@pytest.mark.parametrize("fmi", FMI)
@pytest.mark.parametrize("settings", SOLVERS)
def test_time_events_inside_and_at_communication_points(fmi: int, settings: dict) -> None:
    """x' = +1 until the time event at 0.3 s, then -1 until the one at 0.5 s (a communication
    point), then 0: x(1) = 0.3 - 0.2 = 0.1, exactly for both integrators."""
    slopes = {0: 1.0, 1: -1.0, 2: 0.0}
    plan = {0: 0.3, 1: 0.5, 2: None}

    def update(m: FakeModel) -> None:
        if m.next_event is not None and m.t >= m.next_event:
            m.mode += 1
        m.next_event = plan[m.mode]

    model = FakeModel(fmi, der=lambda t, x, m: [slopes[m.mode]], on_update=update, x0=(0.0,))
    stepper = fake_stepper(model, **settings)
    assert stepper.next_event_time == 0.3
    out = run_grid(stepper, 0.25, 1.0)
    assert out.n_time_events == 2 and out.n_state_events == 0
    assert model.event_times == [0.3, 0.5]
    assert model.x[0] == pytest.approx(0.1, abs=1e-12)
    assert stepper.next_event_time is None
    stepper.close()


def test_time_event_just_below_a_communication_point_is_taken_there() -> None:
    model = FakeModel(2, x0=(0.0,), der=lambda t, x, m: [1.0],
                      on_update=lambda m: setattr(m, "next_event", 0.5 - 1e-14 if m.t < 0.4 else None))
    stepper = fake_stepper(model, solver="cvode")
    out = run_grid(stepper, 0.25, 1.0)
    assert model.event_times == [0.5] and out.n_time_events == 1
    stepper.close()


@pytest.mark.parametrize("fmi", FMI)
@pytest.mark.parametrize("settings", SOLVERS)
def test_termination_requested_in_the_event_update(fmi: int, settings: dict) -> None:
    def update(m: FakeModel) -> None:
        m.terminate = m.t > 0.0

    model = FakeModel(fmi, der=lambda t, x, m: [-1.0], ind=lambda t, x, m: [x[0] - 0.25], nz=1, on_update=update)
    stepper = fake_stepper(model, **settings)
    out = run_grid(stepper, 0.1, 1.0)
    assert out.terminated
    assert out.time == pytest.approx(0.75, abs=1e-10) and stepper.time == out.time
    name = "fmi2NewDiscreteStates" if fmi == 2 else "fmi3UpdateDiscreteStates"
    assert out.reason.startswith(f"terminateSimulation from {name} at t = 0.75")
    assert out.n_state_events == 1
    again = stepper.advance(0.8, 0.9)  # no-op once terminated
    assert again.terminated and again.time == out.time
    stepper.close()


def test_termination_in_the_initial_event_iteration() -> None:
    model = FakeModel(2, on_update=lambda m: setattr(m, "terminate", True))
    stepper = ModelExchangeStepper("fake", model, model.md)
    out = stepper.start(0.0)
    assert out.terminated and out.time == 0.0 and "fmi2NewDiscreteStates at t = 0" in out.reason
    stepper.close()


@pytest.mark.parametrize("fmi", FMI)
def test_completed_integrator_step_after_every_step_and_step_events(fmi: int) -> None:
    def cis(m: FakeModel) -> bool:
        return m.mode == 0 and m.t > 0.5

    def update(m: FakeModel) -> None:
        if m.t > 0.5:
            m.mode = 1

    model = FakeModel(fmi, x0=(1.0,), der=lambda t, x, m: [-x[0]], cis=cis, on_update=update)
    stepper = fake_stepper(model, solver="cvode")
    out = run_grid(stepper, 0.1, 1.0)
    assert out.n_step_events == 1 and len(model.event_times) == 1 and model.event_times[0] > 0.5
    assert model.n_cis == stepper.n_internal_steps > 10  # CV_ONE_STEP: one call per internal step
    assert model.x[0] == pytest.approx(math.exp(-1.0), rel=1e-4)
    stepper.close()


def test_completed_integrator_step_not_needed_uses_normal_mode() -> None:
    model = FakeModel(2, x0=(1.0,), der=lambda t, x, m: [-x[0]], needs_cis=False)
    stepper = fake_stepper(model, solver="cvode", rtol=1e-8)
    run_grid(stepper, 0.1, 1.0)
    assert model.n_cis == 0
    assert model.x[0] == pytest.approx(math.exp(-1.0), rel=1e-6)
    stepper.close()


def test_termination_from_completed_integrator_step() -> None:
    model = FakeModel(3, x0=(1.0,), der=lambda t, x, m: [-x[0]], cis=lambda m: False)
    model._functions["fmi3CompletedIntegratorStep"] = lambda c, no_set, enter, term: (
        enter.__setitem__(0, False), term.__setitem__(0, model.t >= 0.3), 0)[-1]
    stepper = fake_stepper(model, solver="euler", euler_step=0.05)
    out = run_grid(stepper, 0.1, 1.0)
    assert out.terminated and out.time == pytest.approx(0.3, abs=1e-12)
    assert out.reason.startswith("terminateSimulation from fmi3CompletedIntegratorStep at t = 0.3")
    stepper.close()


@pytest.mark.parametrize("settings", SOLVERS)
def test_input_change_through_an_indicator_is_a_state_event(settings: dict) -> None:
    model = FakeModel(2, x0=(0.0,), der=lambda t, x, m: [m.u], ind=lambda t, x, m: [m.u - 0.5], nz=1)
    stepper = fake_stepper(model, **settings)
    stepper.advance(0.0, 0.1)
    model.u = 1.0  # the master sets a continuous input in Continuous-Time Mode ...
    stepper.mark_inputs_changed()  # ... and tells the stepper
    out = stepper.advance(0.1, 0.2)
    assert out.n_state_events == 1 and model.event_times == [0.1]
    assert model.x[0] == pytest.approx(0.1, abs=1e-12)
    stepper.close()


@pytest.mark.parametrize("fmi", FMI)
def test_discrete_inputs_are_set_in_event_mode(fmi: int) -> None:
    model = FakeModel(fmi, x0=(0.0,), der=lambda t, x, m: [m.u])
    stepper = fake_stepper(model, solver="cvode")
    stepper.advance(0.0, 0.5)
    seen = []

    def set_inputs() -> None:
        seen.append(model.in_event_mode)
        model.u = 2.0

    out = stepper.input_event(set_inputs)
    assert seen == [True] and out.n_input_events == 1 and model.event_times == [0.5]
    assert not model.in_event_mode
    stepper.advance(0.5, 1.0)
    assert model.x[0] == pytest.approx(1.0, abs=1e-9)
    stepper.close()


# -- failures ------------------------------------------------------------------------------------


@pytest.mark.parametrize("needs_cis", [True, False], ids=["one-step", "normal"])
def test_cvode_failure_on_nan_derivatives_raises_call_failed(capfd: pytest.CaptureFixture, needs_cis: bool) -> None:
    model = FakeModel(2, x0=(1.0,), der=lambda t, x, m: [math.nan if t > 0.05 else -x[0]], needs_cis=needs_cis)
    stepper = fake_stepper(model, solver="cvode")
    with pytest.raises(CallFailed) as info:
        run_grid(stepper, 0.1, 1.0)
    exc = info.value
    assert exc.instance == "fake" and exc.status == 3
    assert exc.function.startswith("CVode (")
    assert "fmi2GetDerivatives returned non-finite derivatives at t = 0.05" in exc.function
    assert stepper.time == 0.0
    stepper.close()
    out, err = capfd.readouterr()
    assert "WARNING" not in out + err  # SUNDIALS' own messages stay off stdout / stderr


def test_cvode_retries_shorter_after_non_finite_derivatives() -> None:
    """An FMU that returns NaN once (a trial point it cannot evaluate): CVODE retries with a
    shorter step instead of failing, and the solution is unaffected."""
    state = {"armed": True}

    def der(t: float, x: list[float], m: FakeModel) -> list[float]:
        if t > 0.3 and state["armed"]:
            state["armed"] = False
            return [math.nan]
        return [-x[0]]

    model = FakeModel(2, x0=(1.0,), der=der, needs_cis=False)
    stepper = fake_stepper(model, solver="cvode", rtol=1e-8)
    run_grid(stepper, 0.25, 1.0)
    assert not state["armed"]
    assert model.x[0] == pytest.approx(math.exp(-1.0), rel=1e-6)
    stepper.close()


def test_euler_stops_on_nan_derivatives() -> None:
    model = FakeModel(2, x0=(1.0,), der=lambda t, x, m: [math.nan if t > 0.25 else -1.0])
    stepper = fake_stepper(model, solver="euler")
    with pytest.raises(CallFailed, match=r"Euler \(fmi2GetDerivatives returned non-finite derivatives at t = 0.3"):
        run_grid(stepper, 0.1, 1.0)
    stepper.close()


@pytest.mark.parametrize("settings", SOLVERS)
def test_fmi_error_status_raises_call_failed(settings: dict) -> None:
    model = FakeModel(2, x0=(1.0,), der=lambda t, x, m: [-1.0])
    stepper = fake_stepper(model, **settings)
    model.dx_status = 3
    with pytest.raises(CallFailed) as info:
        stepper.advance(0.0, 0.1)
    assert (info.value.instance, info.value.function, info.value.status) == ("fake", "fmi2GetDerivatives", 3)
    stepper.close()


def test_too_many_internal_steps_names_the_instance() -> None:
    def der(t: float, x: list[float], m: FakeModel) -> list[float]:
        return [math.cos(200.0 * t)]

    for needs_cis in (True, False):  # CV_ONE_STEP (our count) and CV_NORMAL (CVODE's mxstep)
        model = FakeModel(2, x0=(0.0,), der=der, needs_cis=needs_cis)
        stepper = fake_stepper(model, solver="cvode", rtol=1e-10, max_internal_steps=5)
        with pytest.raises(CallFailed) as info:
            stepper.advance(0.0, 1.0)
        assert info.value.instance == "fake" and "max_internal_steps = 5" in info.value.function
        stepper.close()


def test_euler_step_must_divide_the_interval() -> None:
    model = FakeModel(2, x0=(1.0,), der=lambda t, x, m: [-1.0])
    stepper = fake_stepper(model, solver="euler", euler_step=0.03)
    with pytest.raises(SystemDefinitionError, match=r"instance 'fake': euler_step = 0\.03 does not divide"):
        stepper.advance(0.0, 0.1)
    stepper.close()
    with pytest.raises(SystemDefinitionError, match="euler_step = 0.03 does not divide the communication step 0.1"):
        MeSolverSettings(solver="euler", euler_step=0.03).validate("fake", step_size=0.1)
    MeSolverSettings(solver="euler", euler_step=0.1 / 3).validate("fake", step_size=0.1)


@pytest.mark.parametrize(("key", "value", "message"), [
    ("solver", "rk4", "solver = 'rk4' must be one of 'cvode', 'euler'"),
    ("method", "radau", "method = 'radau' must be one of 'bdf', 'adams'"),
    ("rtol", -1, "rtol = -1 must be > 0"),
    ("rtol", 0.0, "rtol = 0.0 must be > 0"),
    ("rtol", 2.0, "rtol = 2.0 must be < 1"),
    ("rtol", "1e-6", "rtol = '1e-6' must be a finite number > 0"),
    ("rtol", math.nan, "rtol = nan must be a finite number > 0"),
    ("atol", 0.0, "atol = 0.0 must be > 0"),
    ("euler_step", -0.1, "euler_step = -0.1 must be > 0"),
    ("max_internal_steps", 0, "max_internal_steps = 0 must be >= 1"),
    ("max_internal_steps", 2.5, "max_internal_steps = 2.5 must be an integer >= 1"),
    ("max_internal_steps", True, "max_internal_steps = True must be an integer >= 1"),
])
def test_invalid_settings_name_instance_and_key(key: str, value: Any, message: str) -> None:
    with pytest.raises(SystemDefinitionError) as info:
        MeSolverSettings(**{key: value}).validate("ball")
    assert str(info.value).startswith(f"instance 'ball': {message}")
    model = FakeModel(2)
    with pytest.raises(SystemDefinitionError, match="instance 'ball'"):
        ModelExchangeStepper("ball", model, model.md, MeSolverSettings(**{key: value}))


def test_unknown_settings_key_and_wrong_objects() -> None:
    with pytest.raises(SystemDefinitionError, match="not a model-exchange FMU object"):
        ModelExchangeStepper("ball", object(), SimpleNamespace())
    model = FakeModel(2)
    stepper = ModelExchangeStepper("ball", model, model.md)
    with pytest.raises(CosimError, match="start"):
        stepper.advance(0.0, 0.1)
    stepper.start(0.0)
    with pytest.raises(CosimError, match="model is at t = 0.0"):
        stepper.advance(0.5, 0.6)
    stepper.close()


def test_built_from_an_fmu_instance_and_statistics() -> None:
    model = FakeModel(3, x0=(1.0,), der=lambda t, x, m: [-1.0], ind=lambda t, x, m: [x[0] - 0.25], nz=1)
    inst = SimpleNamespace(name="ball", fmu=model, file=SimpleNamespace(model_description=model.md))
    for stepper in (ModelExchangeStepper.from_instance(inst, MeSolverSettings(solver="euler")),):
        assert (stepper.name, stepper.fmi, stepper.n_states, stepper.n_event_indicators) == ("ball", 3, 1, 1)
        model.x, model.in_event_mode = [1.0], True
        stepper.start(0.0)
        run_grid(stepper, 0.1, 1.0)
        stats = stepper.statistics()
        assert stats["solver"] == "euler" and stats["n_state_events"] == 1
        assert stats["n_internal_steps"] == 11 and stats["n_rhs_evaluations"] == 11  # 10 + the split step
        assert 0 < stats["n_indicator_evaluations"] < 40
        stepper.close()


def test_fmi3_sizes_come_from_the_fmu() -> None:
    """FMI 3: fmi3GetNumberOfContinuousStates / EventIndicators win over the model description
    (structural parameters can change them)."""
    model = FakeModel(3, x0=(1.0, 2.0), der=lambda t, x, m: [-1.0, -2.0])
    model.md.numberOfContinuousStates = 5
    model._functions["fmi3GetNumberOfContinuousStates"] = lambda c, p: (p.contents.__setattr__("value", 2), 0)[1]
    model._functions["fmi3GetNumberOfEventIndicators"] = lambda c, p: (p.contents.__setattr__("value", 0), 0)[1]
    stepper = fake_stepper(model, solver="cvode", rtol=1e-9)
    assert stepper.n_states == 2
    run_grid(stepper, 0.25, 0.5)
    assert model.x == pytest.approx([0.5, 1.0], abs=1e-9)
    stepper.close()
