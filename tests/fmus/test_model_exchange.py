"""Model exchange (FMI 2.0 and 3.0) of the runtime with the BouncingBall and StateSpace test
models: impact times against the analytic ones (ME with CVode, CS with the model's own RK4), the
ME state machine with its mode checks, state vector checks, SetTime rules and FMU state."""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from fmu_harness import FMICallException, Slave
from me_harness import MEInstance

FMI = [pytest.param(2, id="fmi2"), pytest.param(3, id="fmi3")]
G, H0, E, V_MIN = 9.81, 1.0, 0.7, 0.1
#: Every test model and the FMI versions it builds for.
TEST_MODELS = [("BouncingBall", 2), ("BouncingBall", 3), ("Stair", 2), ("Stair", 3), ("StateSpace", 3),
               ("AllTypes", 3), ("Cosine", 2), ("Cosine", 3), ("Gain", 2), ("Gain", 3),
               ("Threshold", 2), ("Threshold", 3)]
ME_MODELS = [(m, v) for m, v in TEST_MODELS if m in ("BouncingBall", "Stair", "StateSpace", "Threshold")]


def analytic_impacts() -> list[float]:
    """Impact times while the speed after the bounce stays >= v_min."""
    t1 = math.sqrt(2 * H0 / G)
    v1 = G * t1
    times, k = [t1], 1
    while E**k * v1 >= V_MIN:
        times.append(times[-1] + 2 * E**k * v1 / G)
        k += 1
    return times


@pytest.fixture
def ball(test_fmu):
    instances: list[MEInstance] = []

    def make(fmi: int, model: str = "BouncingBall") -> MEInstance:
        me = MEInstance(test_fmu(model, fmi))
        instances.append(me)
        return me

    yield make
    for me in instances:
        me.close()


@pytest.mark.parametrize("model, fmi", TEST_MODELS, ids=[f"{m}-fmi{v}" for m, v in TEST_MODELS])
def test_every_test_model_validates(test_fmu, model: str, fmi: int) -> None:
    assert validate_fmu(str(test_fmu(model, fmi))) == []


@pytest.mark.parametrize("model, fmi", ME_MODELS, ids=[f"{m}-fmi{v}" for m, v in ME_MODELS])
@pytest.mark.parametrize("solver", ["CVode", "Euler"])
def test_simulate_fmu_runs_model_exchange(test_fmu, model: str, fmi: int, solver: str) -> None:
    result = simulate_fmu(str(test_fmu(model, fmi)), fmi_type="ModelExchange", solver=solver, stop_time=2.0,
                          output_interval=0.01, step_size=1e-3 if solver == "Euler" else None)
    assert result["time"][-1] == pytest.approx(2.0)
    for name in result.dtype.names:
        assert np.all(np.isfinite(result[name].astype(float))), name


@pytest.mark.parametrize("fmi", FMI)
def test_me_cvode_impact_times_match_the_analytic_ones(test_fmu, fmi: int) -> None:
    result = simulate_fmu(str(test_fmu("BouncingBall", fmi)), fmi_type="ModelExchange", solver="CVode",
                          relative_tolerance=1e-10, stop_time=3.0, output_interval=0.01)
    t, v = result["time"], result["v"]
    impacts = [t[i] for i in range(1, len(t)) if t[i] == t[i - 1] and v[i - 1] < 0 <= v[i]]
    expected = analytic_impacts()
    assert len(impacts) >= len(expected)
    np.testing.assert_allclose(impacts[:len(expected)], expected, rtol=0, atol=1e-6)
    assert result["h"][-1] == 0.0 and result["v"][-1] == 0.0  # at rest on the floor


@pytest.mark.parametrize("fmi", FMI)
def test_cs_impact_times_match_the_analytic_ones(test_fmu, fmi: int) -> None:
    slave = Slave(test_fmu("BouncingBall", fmi))
    try:
        slave.initialize()
        expected = analytic_impacts()
        t, h = 0.0, 0.01
        checked = set()
        for k in range(300):
            slave.step(t, h)
            t = (k + 1) * h
            height, speed = slave.get("h"), slave.get("v")
            previous = [x for x in expected if x <= t]
            if not previous or t >= expected[-1] or (height == 0.0 and speed == 0.0):
                continue
            # the flight since the last impact is a parabola: its start follows from (h, v) at t
            impact = t - (math.sqrt(speed**2 + 2 * G * height) - speed) / G
            assert impact == pytest.approx(previous[-1], abs=1e-9), f"at t = {t}"
            checked.add(len(previous))
        assert checked == set(range(1, len(expected)))
        assert slave.get("h") == 0.0 and slave.get("v") == 0.0
    finally:
        slave.close()


@pytest.mark.parametrize("fmi", FMI)
def test_me_state_vector_derivatives_indicators_and_nominals(ball, fmi: int) -> None:
    me = ball(fmi)
    me.set("h", 2.0)  # a state with a start value: settable before initialization
    me.initialize()
    assert me.states() == [2.0, 0.0]
    assert me.derivatives() == [0.0, -G] and me.indicators() == [2.0] and me.nominals() == [1.0, 1.0]
    info = me.event_iteration()
    assert info[1:] == (False, False, False, False, 0.0)
    me.raw.enterContinuousTimeMode()
    me.raw.setTime(0.1)
    me.set_states([0.5, -1.0])
    assert me.derivatives() == [-1.0, -G] and me.indicators() == [0.5]
    assert me.get("h") == 0.5 and me.get("der(v)") == -G
    assert me.raw.completedIntegratorStep() == (False, False)
    me.set_states([-0.01, -3.0])  # the integrator passed the floor: a state event
    me.raw.enterEventMode()
    _, terminate, _, changed, _, _ = me.update_discrete_states()
    assert changed and not terminate
    assert me.states() == [0.0, pytest.approx(2.1)]
    me.raw.enterContinuousTimeMode()
    me.raw.terminate()


@pytest.mark.parametrize("fmi", FMI)
def test_me_calls_in_the_wrong_mode_name_the_mode(ball, fmi: int) -> None:
    me = ball(fmi)
    with pytest.raises(FMICallException):
        me.states()
    assert "GetContinuousStates must not be called in Instantiated mode" in me.log_text()
    me.raw.reset()
    me.initialize()
    with pytest.raises(FMICallException):
        me.set_states([1.0, 0.0])
    assert "SetContinuousStates must not be called in Event mode" in me.log_text()
    me.raw.reset()
    me.initialize()
    me.event_iteration()
    me.raw.enterContinuousTimeMode()
    with pytest.raises(FMICallException):
        me.update_discrete_states()
    assert "must not be called in Continuous-Time mode" in me.log_text()
    me.raw.reset()
    me.initialize()
    do_step = getattr(me.raw.dll, f"fmi{fmi}DoStep")  # not loaded by fmpy's model-exchange classes
    if fmi == 3:
        do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool] + [ctypes.c_void_p] * 4
        flags = [ctypes.byref(ctypes.c_bool()) for _ in range(3)] + [ctypes.byref(ctypes.c_double())]
        status = do_step(me.raw.component, 0.0, 0.1, True, *flags)
    else:
        do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        status = do_step(me.raw.component, 0.0, 0.1, 1)
    assert status == 3  # error
    assert f"fmi{fmi}DoStep must not be called in Event mode" in me.log_text()


@pytest.mark.parametrize("fmi", FMI)
def test_me_which_variables_may_be_set_in_which_mode(ball, fmi: int) -> None:
    me = ball(fmi)
    me.initialize()
    me.set("e", 0.5)  # tunable parameter in Event mode
    with pytest.raises(FMICallException):
        me.set("g", 1.0)
    assert "BouncingBall.g (parameter, fixed) cannot be set in Event mode" in me.log_text()
    me.raw.reset()
    me.initialize()
    me.event_iteration()
    me.raw.enterContinuousTimeMode()
    with pytest.raises(FMICallException):
        me.set("e", 0.5)
    assert "BouncingBall.e (parameter, tunable) cannot be set in Continuous-Time mode" in me.log_text()
    me.raw.reset()
    me.initialize()
    me.event_iteration()
    me.raw.enterContinuousTimeMode()
    if fmi == 3:
        me.set("h", 0.25)  # FMI 3: continuous states may be set with fmi3SetFloat64 in CT mode
        assert me.states()[0] == 0.25
    else:
        with pytest.raises(FMICallException):
            me.set("h", 0.25)
        assert "cannot be set in Continuous-Time mode" in me.log_text()


@pytest.mark.parametrize("fmi", FMI)
def test_me_state_vector_and_time_checks(ball, fmi: int) -> None:
    me = ball(fmi)

    def in_ct() -> None:
        me.raw.reset()
        me.initialize()
        me.event_iteration()
        me.raw.enterContinuousTimeMode()

    in_ct()
    with pytest.raises(FMICallException):
        me.set_states([1.0, 0.0, 0.0])
    assert "nContinuousStates = 3 but BouncingBall has 2 continuous states" in me.log_text()
    in_ct()
    with pytest.raises(FMICallException):
        me.set_states([math.nan, 0.0])
    assert "BouncingBall.h = nan is not finite" in me.log_text()
    assert me.raw.getReal([1])[0] == 1.0 if fmi == 2 else me.raw.getFloat64([1])[0] == 1.0  # unchanged
    in_ct()
    for t in (0.5, 0.6):
        me.raw.setTime(t)
        me.raw.completedIntegratorStep()
    me.raw.setTime(0.55)  # back in time, but not before the second last completed step
    with pytest.raises(FMICallException):
        me.raw.setTime(0.45)
    assert "time = 0.45: expected a finite time >= 0.5" in me.log_text()


@pytest.mark.parametrize("fmi", FMI)
def test_me_fmu_state_round_trip(ball, fmi: int) -> None:
    me = ball(fmi)
    me.initialize()
    me.event_iteration()
    me.raw.enterContinuousTimeMode()
    me.raw.setTime(0.3)
    me.set_states([0.4, -2.0])
    state = me.get_state()
    me.raw.setTime(0.4)
    me.set_states([0.1, -3.0])
    me.set_state(state)
    assert me.states() == [0.4, -2.0] and me.derivatives() == [-2.0, -G]
    me.set_states([0.2, -2.5])  # still in Continuous-Time mode
    me.free_state(state)


@pytest.mark.parametrize("fmi", FMI)
def test_instances_are_only_what_the_model_provides(test_fmu, fmi: int, tmp_path) -> None:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Model
    from fmpy.fmi3 import FMU3Model

    unzip = extract(str(test_fmu("Cosine", fmi)), unzipdir=tmp_path / "cosine")
    md = read_model_description(unzip)
    assert md.modelExchange is None
    messages: list[str] = []
    model = (FMU3Model if fmi == 3 else FMU2Model)(guid=md.guid, unzipDirectory=unzip,
                                                   modelIdentifier=md.coSimulation.modelIdentifier)
    with pytest.raises(Exception, match="instantiate"):
        if fmi == 3:
            model.instantiate(logMessage=lambda env, status, category, message: messages.append(message.decode()))
        else:
            model.instantiate()
    if fmi == 3:
        assert any("supports co-simulation only" in m for m in messages)
    model.freeLibrary()
    slave = Slave(test_fmu("BouncingBall", fmi), logging_on=True)
    try:
        slave.initialize()
        set_time = getattr(slave.raw.dll, f"fmi{fmi}SetTime")
        set_time.argtypes = [ctypes.c_void_p, ctypes.c_double]
        assert set_time(slave.raw.component, 0.1) == 3
        assert "this instance was instantiated for co-simulation" in slave.log_text()
    finally:
        slave.close()


def test_state_space_array_states_and_continuous_inputs(ball) -> None:
    me = ball(3, "StateSpace")
    me.initialize()
    assert me.nx == 2 and me.nz == 0
    assert me.states() == [1.0, 0.0] and me.get("y") == [1.0]
    me.event_iteration()
    me.raw.enterContinuousTimeMode()
    me.set("u", [2.0])  # a continuous input in Continuous-Time mode
    me.set_states([0.5, 1.0])
    assert me.derivatives() == [1.0, -4.0 * 0.5 - 0.4 * 1.0 + 2.0]
    assert me.get("y") == [0.5] and me.get("der(x)") == [1.0, -0.4 + 2.0 - 2.0]


def test_state_space_cs_matches_the_matrix_exponential(test_fmu) -> None:
    slave_result = simulate_fmu(str(test_fmu("StateSpace", 3)), stop_time=1.0, output_interval=0.1)
    a = np.array([[0.0, 1.0], [-4.0, -0.4]])
    w, vecs = np.linalg.eig(a)
    for t, y in zip(slave_result["time"], slave_result["y"]):
        x = (vecs @ np.diag(np.exp(w * t)) @ np.linalg.inv(vecs) @ np.array([1.0, 0.0])).real
        assert y[0] == pytest.approx(x[0], abs=1e-10)


@pytest.mark.parametrize("fmi", FMI)
def test_source_fmu_with_model_exchange_compiles_with_fmpy(fmi: int, tmp_path) -> None:
    from fmpy import extract
    from fmpy.build import build_platform_binary

    from fmus.build import build_fmu

    models = Path(__file__).resolve().parents[1] / "fmu_models"
    source = build_fmu("BouncingBall", fmi, tmp_path / "out", source=True, models_dir=models)
    unzip = (tmp_path / "unzip").resolve()
    extract(str(source), unzipdir=unzip)
    build_platform_binary(unzip)  # what `fmpy compile` runs
    result = simulate_fmu(str(unzip), fmi_type="ModelExchange", stop_time=1.0, output_interval=0.1)
    assert result["h"][-1] == pytest.approx(0.2250459447, abs=1e-6)
