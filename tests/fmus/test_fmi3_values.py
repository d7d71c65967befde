"""Every FMI 3 type, Binary and arrays (AllTypes test model) and structural parameters with
Configuration Mode (StateSpace test model): round trips (exact for 64-bit integers), range
errors naming the variable and the range, array size mismatches, FMI-3-only tables refused for
FMI 2."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from fmus.build import build_fmu
from fmus.errors import VariableTableError
from fmu_harness import FMICallException, Slave
from me_harness import MEInstance

TYPES = ["Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64"]
START = {"Float32": 3.25, "Float64": 1.2345678901234567, "Int8": -100, "UInt8": 200, "Int16": -30000,
         "UInt16": 60000, "Int32": -2000000000, "UInt32": 4000000000, "Int64": -(2**62) - 3, "UInt64": 2**63 + 5}
#: A new value inside the range, and one outside it, per type.
INSIDE = {"Float32": -0.5, "Float64": 0.1 + 0.2, "Int8": 120, "UInt8": 1, "Int16": 32000, "UInt16": 64999,
          "Int32": 2100000000, "UInt32": 4199999999, "Int64": -(2**62) - 9, "UInt64": 2**64 - 3}
TEST_MODELS_DIR = Path(__file__).resolve().parents[1] / "fmu_models"
OUTSIDE = {"Float32": 2e6, "Float64": -2e12, "Int8": -121, "UInt8": 0, "Int16": 32001, "UInt16": 0,
           "Int32": -2100000001, "UInt32": 4200000001, "Int64": -(2**62) - 11, "UInt64": 2**63 - 1}


@pytest.fixture
def all_types(test_fmu):
    slave = Slave(test_fmu("AllTypes", 3), logging_on=True)
    slave.instantiate()
    yield slave
    slave.close()


def vr(slave: Slave, name: str) -> int:
    return slave.by_name[name].vr


def get(slave: Slave, type_: str, name: str, n: int | None = None) -> list:
    return getattr(slave.raw, f"get{type_}")([vr(slave, name)], *([n] if n is not None else []))


def set_(slave: Slave, type_: str, name: str, values: list) -> None:
    getattr(slave.raw, f"set{type_}")([vr(slave, name)], values)


def restart(slave: Slave) -> None:
    slave.reset()
    slave.enter_initialization()


def test_start_values_are_exact(all_types: Slave) -> None:
    all_types.enter_initialization()
    all_types.exit_initialization()
    for t in TYPES:
        assert get(all_types, t, f"{t}_out") == [START[t]], t
    assert get(all_types, "UInt64", "UInt64_out")[0] == 9223372036854775813  # no float64 round-off
    assert get(all_types, "Int64", "Int64_out")[0] == -4611686018427387907
    assert get(all_types, "Boolean", "Boolean_out") == [True]
    assert get(all_types, "Int64", "Enumeration_out") == [7]
    assert all_types.raw.getString([vr(all_types, "label_out")]) == ["all types"]
    assert all_types.raw.getBinary([vr(all_types, "blob_out")]) == [bytes.fromhex("00ff10a5")]
    assert get(all_types, "Float64", "vec_out", 3) == [1.5, -2.5, 3.5]
    assert get(all_types, "Float64", "mat_out", 6) == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]


def test_every_type_round_trips_through_feedthrough_and_a_step(all_types: Slave) -> None:
    set_(all_types, "String", "label", ["a new label"])
    all_types.raw.setBinary([vr(all_types, "blob")], [b"\x01\x02\x03"])
    all_types.enter_initialization()
    all_types.exit_initialization()
    for t in TYPES:
        set_(all_types, t, f"{t}_in", [INSIDE[t]])
    set_(all_types, "Boolean", "Boolean_in", [False])
    set_(all_types, "Int64", "Enumeration_in", [1])
    set_(all_types, "Float64", "vec_in", [7.0, 8.0, 9.0])
    all_types.step(0.0, 0.1)
    for t in TYPES:
        expected = INSIDE[t] if t != "Float32" else -0.5
        assert get(all_types, t, f"{t}_out") == [expected], t
    assert get(all_types, "UInt64", "UInt64_out")[0] == 2**64 - 3
    assert get(all_types, "Int64", "Int64_out")[0] == -(2**62) - 9
    assert get(all_types, "Boolean", "Boolean_out") == [False]
    assert get(all_types, "Int64", "Enumeration_out") == [1]
    assert get(all_types, "Float64", "vec_out", 3) == [7.0, 8.0, 9.0]
    assert all_types.raw.getString([vr(all_types, "label_out")]) == ["a new label"]
    assert all_types.raw.getBinary([vr(all_types, "blob_out")]) == [b"\x01\x02\x03"]


@pytest.mark.parametrize("type_", TYPES)
def test_every_type_rejects_values_out_of_its_range(all_types: Slave, type_: str) -> None:
    all_types.enter_initialization()
    with pytest.raises(FMICallException):
        set_(all_types, type_, f"{type_}_in", [OUTSIDE[type_]])
    text = all_types.log_text()
    assert f"AllTypes.{type_}_in = " in text and "is out of range: expected" in text
    assert f"<= {type_}_in <=" in text
    restart(all_types)
    assert get(all_types, type_, f"{type_}_in") == [START[type_]]  # the reset restored the start


@pytest.mark.parametrize("type_", ["Float32", "Float64"])
def test_floats_must_be_finite(all_types: Slave, type_: str) -> None:
    all_types.enter_initialization()
    with pytest.raises(FMICallException):
        set_(all_types, type_, f"{type_}_in", [math.inf])
    assert f"AllTypes.{type_}_in = inf is not finite" in all_types.log_text()


def test_enumeration_string_and_binary_limits(all_types: Slave) -> None:
    all_types.enter_initialization()
    with pytest.raises(FMICallException):
        set_(all_types, "Int64", "Enumeration_in", [3])
    assert "AllTypes.Enumeration_in = 3 is not one of the allowed values: expected one of 1 (red), 2 (green), " \
           "7 (blue)" in all_types.log_text()
    restart(all_types)
    with pytest.raises(FMICallException):
        set_(all_types, "Int32", "Enumeration_in", [2])  # FMI 3 enumerations are Int64
    assert "AllTypes.Enumeration_in (value reference 23) is a Enumeration variable, not Int32" in all_types.log_text()
    restart(all_types)
    with pytest.raises(FMICallException):
        set_(all_types, "String", "label", ["x" * 2000])
    assert "AllTypes.label is 2000 characters long: expected at most 1023" in all_types.log_text()
    restart(all_types)
    with pytest.raises(FMICallException):
        all_types.raw.setBinary([vr(all_types, "blob")], [bytes(65)])
    assert "AllTypes.blob is 65 bytes long: expected at most 64 bytes (max_size)" in all_types.log_text()


@pytest.mark.parametrize("n_values", [0, 2], ids=["fewer", "more"])
def test_binary_value_count_must_equal_the_reference_count(all_types: Slave, n_values: int) -> None:
    """Binary variables are scalars: nValues == nValueReferences, neither fewer nor more."""
    all_types.enter_initialization()
    all_types.exit_initialization()
    with pytest.raises(FMICallException):
        all_types.raw.getBinary([vr(all_types, "blob")], nValues=n_values)
    assert f"fmi3GetBinary: nValues = {n_values} but nValueReferences = 1: expected equal counts" in \
        all_types.log_text()


def test_array_sizes_are_checked(all_types: Slave) -> None:
    all_types.enter_initialization()
    all_types.exit_initialization()
    assert all_types.raw.getFloat64([vr(all_types, "vec_out"), vr(all_types, "mat_out")], 9)[3:] == \
        [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    with pytest.raises(FMICallException):
        all_types.raw.setFloat64([vr(all_types, "vec_in")], [1.0, 2.0])
    assert "AllTypes.vec_in has 3 values at dimensions [3] but nValues = 2: expected nValues = 3" in \
        all_types.log_text()
    all_types.reset()
    all_types.enter_initialization()
    with pytest.raises(FMICallException):
        all_types.raw.getFloat64([vr(all_types, "vec_out"), vr(all_types, "mat_out")], 8)
    assert "the 2 value references of AllTypes need 9 values (vec_out: 3, mat_out: 6) but nValues = 8" in \
        all_types.log_text()


def test_fmu_state_keeps_every_type(all_types: Slave) -> None:
    all_types.enter_initialization()
    all_types.exit_initialization()
    state = all_types.get_state()
    data = all_types.serialize(state)
    set_(all_types, "UInt64", "UInt64_in", [2**63 + 100])
    assert get(all_types, "UInt64", "UInt64_out") == [2**63 + 100]
    restored = all_types.deserialize(data)
    all_types.set_state(restored)
    assert get(all_types, "UInt64", "UInt64_out") == [2**63 + 5]
    all_types.free_state(state)
    all_types.free_state(restored)


def test_no_configuration_mode_without_structural_parameters(all_types: Slave) -> None:
    with pytest.raises(FMICallException):
        all_types.raw.enterConfigurationMode()
    assert "fmi3EnterConfigurationMode is not supported by AllTypes (the FMU has no structural parameters)" in \
        all_types.log_text()


# ---- structural parameters (StateSpace) -----------------------------------------------------------


@pytest.fixture
def state_space(test_fmu):
    slave = Slave(test_fmu("StateSpace", 3), logging_on=True)
    slave.instantiate()
    yield slave
    slave.close()


def test_configuration_mode_resizes_the_arrays(state_space: Slave) -> None:
    s = state_space
    s.raw.enterConfigurationMode()
    set_(s, "UInt64", "n", [3])
    s.raw.exitConfigurationMode()
    s.raw.setFloat64([vr(s, "B")], [0.0, 0.0, 1.0])
    s.enter_initialization()
    assert s.raw.getFloat64([vr(s, "A")], 9) == [0.0, 1.0, 0.0, -4.0, -0.4, 0.0, 0.0, 0.0, 0.0]
    assert s.raw.getFloat64([vr(s, "x0")], 3) == [1.0, 0.0, 0.0]
    assert s.raw.getFloat64([vr(s, "C")], 3) == [1.0, 0.0, 0.0]
    assert get(s, "UInt64", "n") == [3]
    s.exit_initialization()
    assert s.raw.getFloat64([vr(s, "der(x)")], 3) == [0.0, -4.0, 0.0]
    with pytest.raises(FMICallException):
        s.raw.getFloat64([vr(s, "A")], 4)
    assert "StateSpace.A has 9 values at dimensions [3, 3] but nValues = 4: expected nValues = 9" in s.log_text()


def test_structural_parameters_only_in_configuration_mode(state_space: Slave) -> None:
    s = state_space
    with pytest.raises(FMICallException):
        set_(s, "UInt64", "n", [3])
    assert "StateSpace.n is a structural parameter: it can be set only in Configuration mode (call " \
           "fmi3EnterConfigurationMode first), not in Instantiated mode" in s.log_text()
    s.reset()
    s.raw.enterConfigurationMode()
    with pytest.raises(FMICallException):
        set_(s, "UInt64", "n", [9])
    assert "StateSpace.n = 9 is out of range: expected 1 <= n <= 8" in s.log_text()
    s.reset()
    s.raw.enterConfigurationMode()
    with pytest.raises(FMICallException):
        s.raw.setFloat64([vr(s, "x0")], [0.0, 0.0])
    assert "StateSpace.x0 cannot be set in Configuration mode: only structural parameters can" in s.log_text()
    s.reset()
    s.initialize()
    with pytest.raises(FMICallException):
        s.raw.enterConfigurationMode()
    assert "Reconfiguration Mode (from Step mode, for tunable structural parameters) is not supported" in \
        s.log_text()


def test_model_exchange_state_count_follows_the_structural_parameter(test_fmu) -> None:
    me = MEInstance(test_fmu("StateSpace", 3))
    try:
        assert me.nx == 2
        me.raw.enterConfigurationMode()
        me.raw.setUInt64([me.vr("n")], [4])
        me.raw.exitConfigurationMode()
        assert me.nx == 4
        me.initialize()
        assert me.states() == [1.0, 0.0, 0.0, 0.0] and me.nominals() == [1.0] * 4
        assert me.derivatives() == [0.0, -4.0, 0.0, 0.0]
    finally:
        me.close()


@pytest.mark.parametrize("model, variable, what", [("StateSpace", "n", "type UInt64"),
                                                   ("AllTypes", "Float32_in", "type Float32")])
def test_fmi3_only_tables_refuse_fmi2(model: str, variable: str, what: str, tmp_path) -> None:
    with pytest.raises(VariableTableError) as info:
        build_fmu(model, 2, tmp_path, models_dir=TEST_MODELS_DIR)
    assert f"{model}.{variable}: {what} exists in FMI 3.0 only" in str(info.value)
    assert "for FMI 3 only" in str(info.value)
