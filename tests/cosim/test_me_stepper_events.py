"""Events, termination, failures and settings of `cosim.model_exchange.ModelExchangeStepper`, on
`FakeModel` (tests/cosim/me_fake_model.py), whose behaviour is known exactly. The comparisons with
fmpy on third-party FMUs are in test_me_stepper.py."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import pytest

from cosim.errors import CosimError, SystemDefinitionError
from cosim.instance import CallFailed
from cosim.model_exchange import MeSolverSettings, ModelExchangeStepper
from me_fake_model import FakeModel, fake_stepper, run_grid

SOLVERS = [pytest.param({"solver": "cvode"}, id="cvode"), pytest.param({"solver": "euler"}, id="euler")]
FMI = [pytest.param(2, id="fmi2"), pytest.param(3, id="fmi3")]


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
