"""FMI conformance of every built FMU (FMI 2.0 and 3.0) and of the runtime's checks.

Part 1 runs on every discovered model: fmpy validation, simulate_fmu, the co-simulation life
cycle through FMU2Slave/FMU3Slave, bit-identical reruns after reset, FMU state get/set and
(de)serialisation, and rejection of invalid parameter and input values with the variable named
in the log and no non-finite output afterwards.

Part 2 uses the probe model (tests/fmus/conftest.py) to pin the runtime's behaviour exactly.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from fmu_harness import MODEL_FMI, FMICallException, Slave, all_finite

N_STEPS = 100


def _step_size(slave: Slave) -> float:
    experiment = slave.description.defaultExperiment
    if experiment is not None and experiment.stepSize:
        return float(experiment.stepSize)
    return 1e-3


def _input_pattern(slave: Slave, k: int) -> dict[str, Any]:
    """Deterministic, small, in-range input values for step k."""
    values: dict[str, Any] = {}
    for v in slave.inputs():
        if v.type != "Float64":
            continue
        base = v.start if v.start is not None else 0.0
        x = base + 1e-3 * math.sin(0.05 * k)
        if v.min is not None:
            x = max(x, v.min)
        if v.max is not None:
            x = min(x, v.max)
        values[v.name] = x
    return values


def _bits(values: dict[str, Any]) -> dict[str, Any]:
    """Values with floats replaced by their IEEE bit pattern (exact comparison, NaN-safe)."""
    return {k: struct.pack("<d", x) if isinstance(x, float) else x for k, x in values.items()}


def _run(slave: Slave, n: int, t0: float = 0.0, k0: int = 0) -> list[dict[str, Any]]:
    h = _step_size(slave)
    trace = []
    t = t0
    for k in range(k0, k0 + n):
        for name, x in _input_pattern(slave, k).items():
            slave.set(name, x)
        slave.step(t, h)
        t += h
        trace.append(_bits(slave.read_all()))
    return trace


@pytest.fixture
def slave(request: pytest.FixtureRequest, built_fmu) -> Slave:
    model, fmi = request.param
    s = Slave(built_fmu(model, fmi))
    yield s
    s.close()


def _with_slave(argnames: str = "slave"):
    return pytest.mark.parametrize(argnames, [pytest.param((p.values[0], p.values[1]), id=p.id)
                                              for p in MODEL_FMI], indirect=True)


# ---- part 1: every model --------------------------------------------------------------------


@pytest.mark.parametrize("model, fmi", MODEL_FMI)
def test_validate_fmu_is_clean(model: str, fmi: int, built_fmu) -> None:
    assert validate_fmu(str(built_fmu(model, fmi))) == []


@pytest.mark.parametrize("model, fmi", MODEL_FMI)
def test_simulate_fmu_runs_with_finite_outputs(model: str, fmi: int, built_fmu) -> None:
    path = built_fmu(model, fmi)
    result = simulate_fmu(str(path), stop_time=0.2, output_interval=0.01)
    assert len(result) > 10
    for name in result.dtype.names:
        column = result[name]
        if column.dtype.kind == "f":
            assert all(math.isfinite(x) for x in column), f"{model} FMI {fmi}: {name} not finite"


@_with_slave()
def test_life_cycle_through_fmpy_slave(slave: Slave) -> None:
    slave.initialize()
    assert all_finite(slave.read_all())
    _run(slave, 20)
    slave.terminate()
    assert all_finite(slave.read_all())  # get is allowed after terminate
    slave.free()


@_with_slave()
def test_reset_gives_bit_identical_reruns(slave: Slave) -> None:
    slave.initialize()
    first = _run(slave, N_STEPS)
    slave.reset()
    slave.initialize()
    second = _run(slave, N_STEPS)
    assert first == second


@_with_slave()
def test_fmu_state_restores_bit_identically(slave: Slave) -> None:
    slave.initialize()
    _run(slave, 30)
    h = _step_size(slave)
    t_saved = 30 * h
    state = slave.get_state()
    first = _run(slave, 30, t0=t_saved, k0=30)
    slave.set_state(state)
    second = _run(slave, 30, t0=t_saved, k0=30)
    assert first == second
    # serialise, continue elsewhere, deserialise and restore: the same again
    data = slave.serialize(state)
    restored = slave.deserialize(data)
    slave.set_state(restored)
    third = _run(slave, 30, t0=t_saved, k0=30)
    assert third == first
    slave.free_state(state)
    slave.free_state(restored)


def _bad_values(v) -> list[float]:
    values = [math.nan, math.inf, -math.inf]
    if v.min is not None:
        values.append(v.min - max(1.0, abs(v.min)))
    if v.max is not None:
        values.append(v.max + max(1.0, abs(v.max)))
    return values


@_with_slave()
def test_invalid_parameters_are_rejected_with_the_variable_named(slave: Slave) -> None:
    model = slave.description.modelName
    checked = 0
    slave.instantiate()
    for v in slave.parameters():
        if v.type != "Float64":
            continue
        for bad in _bad_values(v):
            slave.reset()
            slave.enter_initialization()
            slave.messages.clear()
            with pytest.raises(FMICallException):
                slave.set(v.name, bad)
            assert f"{model}.{v.name}" in slave.log_text(), slave.log_text()
            assert all_finite(slave.read_all())
            checked += 1
    if any(v.type == "Float64" for v in slave.parameters()):
        assert checked > 0


@_with_slave()
def test_non_finite_inputs_are_rejected_and_outputs_stay_finite(slave: Slave) -> None:
    model = slave.description.modelName
    slave.initialize()
    _run(slave, 5)
    h = _step_size(slave)
    for v in slave.inputs():
        if v.type != "Float64":
            continue
        for bad in _bad_values(v):
            state = slave.get_state()
            slave.messages.clear()
            with pytest.raises(FMICallException):
                slave.set(v.name, bad)
            assert f"{model}.{v.name}" in slave.log_text()
            assert all_finite(slave.read_all())
            with pytest.raises(FMICallException):  # error state: no more steps until reset
                slave.step(5 * h, h)
            slave.reset()
            slave.set_state(state)  # back to step mode at t = 5 h
            slave.free_state(state)
    _run(slave, 3, t0=5 * h)


# ---- part 2: the probe model pins the runtime ----------------------------------------------------

FMI_VERSIONS = [pytest.param(2, id="fmi2"), pytest.param(3, id="fmi3")]


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def probe(request: pytest.FixtureRequest, probe_fmus: dict[int, Any]) -> Slave:
    s = Slave(probe_fmus[request.param])
    s.instantiate()
    yield s
    s.close()


def test_probe_xml_is_valid(probe_fmus: dict[int, Any]) -> None:
    for path in probe_fmus.values():
        assert validate_fmu(str(path)) == []


def test_out_of_range_message_names_variable_and_range(probe: Slave) -> None:
    probe.enter_initialization()
    with pytest.raises(FMICallException):
        probe.set("p_pos", -1.0)
    assert "Probe.p_pos = -1 is out of range: expected 0 < p_pos <= 1e6" in probe.log_text()


@pytest.mark.parametrize("value, ok", [(0.0, False), (1e-300, True), (1e6, True), (1e6 * (1 + 1e-12), False)])
def test_exclusive_and_inclusive_bounds(probe: Slave, value: float, ok: bool) -> None:
    probe.enter_initialization()
    if ok:
        probe.set("p_pos", value)
        probe.exit_initialization()
        assert probe.get("p_pos") == value
    else:
        with pytest.raises(FMICallException):
            probe.set("p_pos", value)


def test_enum_values_are_enforced(probe: Slave) -> None:
    probe.enter_initialization()
    probe.set("mode", 3)
    with pytest.raises(FMICallException):
        probe.set("mode", 2)
    assert "Probe.mode = 2 is not one of the allowed values: expected one of 0 (off), 1 (on), 3 (turbo)" \
        in probe.log_text()


def test_int_bounds_and_string_and_boolean(probe: Slave) -> None:
    probe.enter_initialization()
    probe.set("mode", 1)
    probe.set("count", 100)
    probe.set("label", "hello")
    probe.set("flag", True)
    probe.exit_initialization()
    assert probe.get("count") == 100
    assert probe.get("label") == "hello"
    assert probe.get("on") in (True, 1)
    probe.reset()
    probe.enter_initialization()
    with pytest.raises(FMICallException):
        probe.set("count", 101)
    probe.reset()
    probe.enter_initialization()
    with pytest.raises(FMICallException):
        probe.set("label", "x" * 1024)
    assert "Probe.label is 1024 characters long" in probe.log_text()


def test_fixed_parameter_cannot_change_in_step_mode_but_tunable_can(probe: Slave) -> None:
    probe.initialize()
    probe.set("u", 1.5)
    assert probe.get("y") == 3.0  # lazy output update: gain 2 * u, no doStep needed
    probe.set("gain", -4.0)
    assert probe.get("y") == -6.0
    with pytest.raises(FMICallException):
        probe.set("p_pos", 2.0)
    assert "Probe.p_pos (parameter, fixed) cannot be set in Step mode" in probe.log_text()


def test_outputs_cannot_be_set_and_types_are_checked(probe: Slave) -> None:
    probe.initialize()
    with pytest.raises(FMICallException):
        probe.set("y", 1.0)
    assert "Probe.y has causality output and cannot be set" in probe.log_text()
    probe.reset()
    probe.initialize()
    with pytest.raises(FMICallException):
        probe.get_vr("Float64", [probe.by_name["nsteps"].vr])
    assert "is a Int32 variable, not Float64" in probe.log_text()
    probe.reset()
    probe.initialize()
    with pytest.raises(FMICallException):
        probe.get_vr("Float64", [999])
    assert "unknown value reference 999" in probe.log_text()


def test_time_is_value_reference_zero(probe: Slave) -> None:
    probe.initialize(start=1.0)
    probe.step(1.0, 0.25)
    assert probe.get_vr("Float64", [0]) == [1.25]


def test_model_error_restores_data_and_blocks_until_reset(probe: Slave) -> None:
    probe.initialize()
    probe.set("u", 1.0)
    probe.step(0.0, 0.5)
    assert probe.get("acc") == 0.5
    probe.set("u", 7.0)
    with pytest.raises(FMICallException):
        probe.step(0.5, 0.5)
    assert "u = 7 is the test failure input" in probe.log_text()
    assert probe.get("acc") == 0.5  # restored, not NaN
    with pytest.raises(FMICallException):
        probe.step(0.5, 0.5)
    assert "error state" in probe.log_text()
    probe.reset()
    probe.initialize()
    assert probe.get("acc") == 0.0


def test_fatal_error_allows_only_free(probe: Slave) -> None:
    probe.initialize()
    probe.set("u", 666.0)
    with pytest.raises(FMICallException) as info:
        probe.step(0.0, 0.1)
    assert info.value.status == 4
    for call in (lambda: probe.get("y"), probe.reset, lambda: probe.step(0.0, 0.1)):
        with pytest.raises(FMICallException):
            call()
    assert "only free the instance" in probe.log_text()
    probe.free()


def test_model_nan_is_caught_by_the_runtime(probe: Slave) -> None:
    probe.initialize()
    probe.set("u", 13.0)
    with pytest.raises(FMICallException):
        probe.step(0.0, 0.1)
    assert "non-finite value Probe.acc" in probe.log_text()
    assert all_finite(probe.read_all())


def test_relation_check_in_initialize(probe: Slave) -> None:
    probe.enter_initialization()
    probe.set("count", 60)
    with pytest.raises(FMICallException):
        probe.exit_initialization()
    assert "Probe.count = 60 needs Probe.mode != 0" in probe.log_text()


def test_step_size_and_communication_point_checks(probe: Slave) -> None:
    probe.initialize()
    probe.step(0.0, 0.0)  # a zero step is a no-op
    with pytest.raises(FMICallException):
        probe.step(0.0, -0.1)
    probe.reset()
    probe.initialize()
    with pytest.raises(FMICallException):
        probe.step(0.3, 0.1)
    assert "currentCommunicationPoint = 0.3 but Probe is at time 0" in probe.log_text()


def test_stop_time_is_enforced(probe: Slave) -> None:
    probe.enter_initialization(0.0, 1.0)
    probe.exit_initialization()
    probe.step(0.0, 1.0)
    with pytest.raises(FMICallException):
        probe.step(1.0, 0.5)
    assert "passes stopTime" in probe.log_text()


def test_calls_in_the_wrong_mode_are_errors(probe: Slave) -> None:
    with pytest.raises(FMICallException):
        probe.step(0.0, 0.1)
    assert "must not be called in Instantiated mode" in probe.log_text()


def test_state_of_another_instance_round_trips(probe: Slave, probe_fmus: dict[int, Any]) -> None:
    probe.initialize()
    probe.set("u", 2.0)
    probe.step(0.0, 0.5)
    data = probe.serialize(probe.get_state())
    other = Slave(probe_fmus[probe.fmi])
    try:
        other.instantiate()
        other.set_state(other.deserialize(data))
        assert other.get("acc") == 1.0
        other.step(0.5, 0.5)
        assert other.get("acc") == 2.0
        with pytest.raises(FMICallException):
            other.deserialize(data[:-1])
    finally:
        other.close()


def test_wrong_token_fails_to_instantiate(probe_fmus: dict[int, Any]) -> None:
    from fmpy.fmi2 import FMU2Slave
    from fmpy import extract

    unzip = extract(str(probe_fmus[2]))
    wrong = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=unzip,
                      modelIdentifier="Probe", instanceName="x")
    with pytest.raises(Exception, match="Failed to instantiate"):
        wrong.instantiate()
    wrong.freeLibrary()


def test_unknown_log_category_is_an_error(probe: Slave) -> None:
    from ctypes import c_char_p

    categories = (c_char_p * 1)(b"logNonsense")
    status_call = probe.raw.fmi3SetDebugLogging if probe.fmi == 3 else probe.raw.fmi2SetDebugLogging
    with pytest.raises(FMICallException):
        status_call(probe.raw.component, True, 1, categories)
    assert "unknown log category 'logNonsense'" in probe.log_text()


@_with_slave()
def test_fmu_state_restores_the_stop_time_and_every_field(slave: Slave) -> None:
    """A state saved under one experiment (stop time 1 s, at t = 0.5 s) and restored into the same
    instance re-set up with another experiment (stop time 10 s, at t = 0.2 s) brings back the
    time, the stop time, the mode and every value: the saved and the restored instance then agree on
    every output and on which steps are legal."""
    h = _step_size(slave)
    slave.instantiate()
    slave.enter_initialization(0.0, stop=1.0)
    slave.exit_initialization()
    n = int(round(0.5 / h))
    _run(slave, n)
    t_saved = n * h
    state = slave.get_state()
    expected = _bits(slave.read_all())
    data = slave.serialize(state)
    slave.reset()
    slave.enter_initialization(0.0, stop=10.0)
    slave.exit_initialization()
    _run(slave, int(round(0.2 / h)))
    slave.set_state(state)
    assert _bits(slave.read_all()) == expected               # every value
    assert slave.serialize(slave.get_state()) == data        # every field of the saved state, bit for bit
    with pytest.raises(FMICallException):
        slave.step(t_saved, 1.0 - t_saved + 10 * h)          # the restored stop time (1 s) forbids it
    slave.reset()
    slave.enter_initialization(0.0, stop=10.0)
    slave.exit_initialization()
    slave.set_state(slave.deserialize(data))
    slave.step(t_saved, h)                                    # the restored time: t_saved is legal ...
    with pytest.raises(FMICallException):
        slave.step(0.2, h)                                    # ... the other experiment's time is not
    slave.free_state(state)
