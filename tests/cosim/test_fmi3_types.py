"""Every FMI 3 type as start value and as signal, arrays and structural parameters, through the
master, on the runtime's test models (tests/fmu_models: AllTypes, StateSpace)."""

from __future__ import annotations

import json

import fmpy
import numpy as np
import pytest

from cosim.errors import CosimError, SystemDefinitionError
from cosim.master import Master
from cosim.port import OpenLoopPort
from cosim.system import System
from cosim.system_toml import load_system

pytestmark = pytest.mark.usefixtures("both_engines")  # every test on the kernel and the Python path

pytest.importorskip("fmus")

NUMERIC = ["Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64",
           "Boolean", "Enumeration"]


@pytest.fixture(scope="module")
def all_types(test_fmu):
    return test_fmu("AllTypes", 3)


@pytest.fixture(scope="module")
def state_space(test_fmu):
    return test_fmu("StateSpace", 3)


def _chain(all_types, start_a: dict) -> System:
    """a.<T>_out -> b.<T>_in for every numeric type and the arrays."""
    s = System("types", 0.1, 0.5).add_fmu("a", all_types, start=start_a).add_fmu("b", all_types)
    for t in NUMERIC:
        s.connect(f"a.{t}_out", f"b.{t}_in").record(f"b.{t}_out")
    s.connect("a.vec_out", "b.vec_in").record("b.vec_out", "a.mat_out")
    return s


def test_every_numeric_type_crosses_a_connection_exactly(tmp_path, all_types):
    start = {"Int64_in": -(2**62) - 7, "UInt64_in": 2**64 - 2, "UInt32_in": 4_200_000_000, "Int8_in": -120,
             "Enumeration_in": "green", "Boolean_in": False, "Float32_in": 0.1, "vec_in": [1e300, -0.0, 5e-324],
             "mat": [[1.0, 2.0, 3.0], [4.0, 5.0, 6.5]]}
    with Master(_chain(all_types, start)) as m:
        r = m.run(out_dir=tmp_path / "run")
    last = {t: r[f"b.{t}_out"][-1] for t in NUMERIC}
    assert last["Int64"] == -(2**62) - 7 and r["b.Int64_out"].dtype == np.int64
    assert last["UInt64"] == 2**64 - 2 and r["b.UInt64_out"].dtype == np.uint64  # a float64 would give 2**64
    assert last["UInt32"] == 4_200_000_000 and last["Int8"] == -120 and last["Enumeration"] == 2
    assert last["Boolean"] == 0.0
    assert last["Float32"] == float(np.float32(0.1)) != 0.1  # rounded to float32 once, then exact
    assert [r[f"b.vec_out[{i}]"][-1] for i in (1, 2, 3)] == [1e300, -0.0, 5e-324]
    assert [r[f"a.mat_out[{i},{j}]"][-1] for i in (1, 2) for j in (1, 2, 3)] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.5]
    # the run folder keeps the exact integers and every column's type
    from cosim.recording import load_run

    back = load_run(tmp_path / "run")
    assert back["b.UInt64_out"][-1] == 2**64 - 2 and back["b.Int64_out"].dtype == np.int64
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["column_types"]["b.UInt8_out"] == "UInt8" and meta["column_types"]["b.vec_out[2]"] == "Float64"
    # every parameter (arrays, Binary, String) read back after initialisation
    params = meta["fmus"]["a"]["parameters"]
    assert params["mat"] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.5] and params["blob"] == "00ff10a5"
    assert params["label"] == "all types"


def test_elements_of_a_matrix_are_addressed_row_major(all_types):
    """mat_out[i,j] (shape [2, 3], FMI 3 row-major, 1-based) carries mat's element (i - 1) * 3 + j,
    as a connection source, a recorded element and a measured signal."""
    mat = [10.0, 20.0, 30.0, 40.0, 50.0, 60.0]
    s = System("elements", 0.1, 0.2).add_fmu("a", all_types, start={"mat": mat})
    seen = []
    for i in (1, 2):
        for j in (1, 2, 3):
            b = f"b{i}{j}"
            s.add_fmu(b, all_types).connect(f"a.mat_out[{i},{j}]", f"{b}.Float64_in").record(f"{b}.Float64_out")
            s.measure(f"m{i}{j}", f"a.mat_out[{i},{j}]")
    s.record("a.mat_out[2,1]")

    class Spy(OpenLoopPort):
        def exchange(self, t, measured, out):
            seen.append(list(measured))

    names = [f"m{i}{j}" for i in (1, 2) for j in (1, 2, 3)]
    with Master(s) as m:
        r = m.run(Spy([], lambda t: [], names))
    assert [r[f"b{i}{j}.Float64_out"][-1] for i in (1, 2) for j in (1, 2, 3)] == mat
    assert r["a.mat_out[2,1]"][-1] == 40.0
    assert seen[-1] == mat


def test_string_and_binary_start_values(all_types):
    s = System("sb", 0.1, 0.2).add_fmu("a", all_types, start={"label": "héllo", "blob": "0xDEADbeef00"})
    with Master(s) as m:
        m.run()
        assert m.instances["a"].read(["label_out", "blob_out"]) == {"label_out": "héllo", "blob_out": "deadbeef00"}


def test_single_fmu_matches_simulate_fmu_bit_for_bit(all_types):
    s = System("one", 0.1, 1.0).add_fmu("a", all_types).record(*[f"a.{t}_out" for t in ("Float32", "Float64", "Int16")])
    with Master(s) as m:
        r = m.run()
    ref = fmpy.simulate_fmu(str(all_types), stop_time=1.0, output_interval=0.1,
                            output=["Float32_out", "Float64_out", "Int16_out"])
    for t in ("Float32", "Float64", "Int16"):
        assert np.array_equal(r[f"a.{t}_out"], ref[f"{t}_out"].astype(np.float64))


def test_integer_signals_reach_the_controller(all_types):
    s = System("ctl", 0.1, 0.3).add_fmu("a", all_types, start={"Int16_in": -31000, "UInt32_in": 7})
    s.measure("i16", "a.Int16_out").measure("u32", "a.UInt32_out").measure("v2", "a.vec_out[2]")
    seen = []

    class Spy(OpenLoopPort):
        def exchange(self, t, measured, out):
            seen.append(measured.copy())

    with Master(s) as m:
        m.run(Spy([], lambda t: [], ["i16", "u32", "v2"]))
    assert [list(x) for x in seen] == [[-31000.0, 7.0, -2.5]] * 4


@pytest.mark.parametrize("src,dst,match", [
    ("a.Int8_out", "b.Int16_in", "type mismatch, output 'a.Int8_out' is Int8 but input 'b.Int16_in' is Int16"),
    ("a.Float32_out", "b.Float64_in", "type mismatch"),
    ("a.vec_out", "b.Float64_in", r"shape mismatch, output 'a.vec_out' has shape \[3\] but input 'b.Float64_in'"),
    ("a.mat_out", "b.vec_in", r"shape mismatch, output 'a.mat_out' has shape \[2, 3\] but input 'b.vec_in' has "
                              r"shape \[3\]"),
    ("a.Float64_out", "b.vec_in[2]", r"'b.vec_in\[2\]' is one element of the array input 'b.vec_in'"),
])
def test_connection_checks(all_types, src, dst, match):
    s = System("bad", 0.1, 1.0).add_fmu("a", all_types).add_fmu("b", all_types).connect(src, dst)
    with pytest.raises(SystemDefinitionError, match=match):
        s.check()


@pytest.mark.parametrize("m", [1, 2, 4])
def test_arrays_of_the_same_rank_and_other_sizes_are_not_connected(all_types, state_space, m):
    """vec_out has shape [3]; StateSpace's input u has shape [m] (structural parameter)."""
    s = System("bad", 0.1, 1.0).add_fmu("a", all_types).add_fmu("ss", state_space, start={"m": m})
    s.connect("a.vec_out", "ss.u")
    with pytest.raises(SystemDefinitionError, match=rf"shape mismatch, output 'a.vec_out' has shape \[3\] but input "
                                                    rf"'ss.u' has shape \[{m}\]"):
        s.check()


@pytest.mark.parametrize("start,match", [
    ({"UInt8_in": 256}, r"'a.UInt8_in' = 256: out of the UInt8 range \[0, 255\]"),
    ({"UInt16_in": -1}, r"out of the UInt16 range"),
    ({"UInt8_in": 251}, r"'a.UInt8_in' = 251: out of the range the FMU declares \[1, 250\]"),
    ({"Int8_in": 121}, r"'a.Int8_in' = 121: out of the range the FMU declares \[-120, 120\]"),
    ({"Float32_in": 1e39}, r"out of the Float32 range"),
    ({"mat": [1.0, 2.0]}, r"'a.mat': expected 6 values for shape \[2, 3\], got 2"),
    ({"mat": 1.0}, r"the variable is an array of shape \[2, 3\]; give a list of 6 values"),
    ({"blob": "xyz"}, r"Binary expects a hex string"),
    ({"Enumeration_in": "purple"}, r"not an item of .*items: red \(1\), green \(2\), blue \(7\)"),
    ({"Boolean_out": True}, r"only parameters and inputs take start values"),
])
def test_start_value_checks(all_types, start, match):
    with pytest.raises(SystemDefinitionError, match=match):
        System("bad", 0.1, 1.0).add_fmu("a", all_types, start=start).check()


def test_state_space_matches_simulate_fmu_and_element_columns(state_space):
    # a binary-fraction step: fmpy passes t(k+1) - t(k) as the step, the master h; equal only then
    s = System("ss", 1 / 128, 2.0).add_fmu("ss", state_space).record("ss.y", "ss.x")
    with Master(s) as m:
        r = m.run()
    assert "ss.x[1]" in r.columns and "ss.x[2]" in r.columns and "ss.y[1]" in r.columns
    ref = fmpy.simulate_fmu(str(state_space), stop_time=2.0, output_interval=1 / 128, output=["y"])
    assert np.array_equal(r["ss.y[1]"], np.array([row[0] for row in ref["y"]]))
    assert np.ptp(r["ss.y[1]"]) > 0.5  # the damped oscillator moves


def test_structural_parameter_from_toml_resizes_the_arrays(tmp_path, state_space, all_types):
    """n = 3 states and r = 3 outputs set in the system file (configuration mode); the 3-element
    output drives AllTypes' 3-element array input."""
    path = tmp_path / "ss.toml"
    path.write_text(f"""
[system]
name = "ss3"
step_size = 0.01
stop_time = 1.0
[fmus.ss]
fmu = "{state_space}"
[fmus.ss.start]
n = 3
r = 3
A = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-6.0, -11.0, -6.0]]
B = [[0.0], [0.0], [1.0]]
C = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
D = [[0.0], [0.0], [0.0]]
x0 = [1.0, 0.0, 0.0]
[fmus.t]
fmu = "{all_types}"
[[connections]]
from = "ss.y"
to = "t.vec_in"
[recording]
variables = ["ss.x", "t.vec_out"]
""")
    system = load_system(path)
    with Master(system) as m:
        assert m.checked.shapes["ss"]["A"] == (3, 3) and m.checked.shapes["ss"]["y"] == (3,)
        r = m.run()
    x = np.column_stack([r[f"ss.x[{i}]"] for i in (1, 2, 3)])
    # x' = A x with poles -1, -2, -3 from x0 = e1: x1(t) = 3 e^-t - 3 e^-2t + e^-3t
    t = r.time
    np.testing.assert_allclose(x[:, 0], 3 * np.exp(-t) - 3 * np.exp(-2 * t) + np.exp(-3 * t), atol=1e-6)
    np.testing.assert_array_equal(np.column_stack([r[f"t.vec_out[{i}]"] for i in (1, 2, 3)]), x)


def test_structural_parameter_change_needs_consistent_arrays(state_space):
    with pytest.raises(SystemDefinitionError, match=r"'ss.A': expected 9 values for shape \[3, 3\], got 4"):
        System("bad", 0.01, 1.0).add_fmu("ss", state_space, start={"n": 3, "A": [[0, 1], [-1, 0]]}).check()


def test_rerun_with_other_structural_parameters_needs_a_new_master(state_space):
    s = System("ss", 0.01, 0.1).add_fmu("ss", state_space)
    with Master(s) as m:
        other = s.copy()
        other.set_start("ss.n", 3)
        other.set_start("ss.A", [[0.0] * 3] * 3)
        other.set_start("ss.B", [[0.0]] * 3)
        other.set_start("ss.C", [[1.0, 0.0, 0.0]])
        other.set_start("ss.x0", [1.0, 0.0, 0.0])
        with pytest.raises(CosimError, match="change structural parameters .* create a new Master"):
            m.use_start_values(other)
