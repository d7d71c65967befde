"""FMI 3 features on a third-party FMU (gemseo-fmu's PythonFMU3 FMU3Model: an array output, Int64,
String, Enumeration inputs) and what stays unsupported (clocks, scheduled execution), refused
with a message that names what the FMU needs."""

from __future__ import annotations

import fmpy
import numpy as np
import pytest

from cosim.errors import FmuFileError, SystemDefinitionError
from cosim.fmu_file import FmuFile
from cosim.master import Master
from cosim.system import System

pytestmark = pytest.mark.usefixtures("both_engines")  # every test on the kernel and the Python path


def _f3(gemseo_dir, **start) -> System:
    return System("f3", 0.1, 1.0).add_fmu("m", gemseo_dir / "FMU3Model.fmu", start=start)


def test_array_output_recorded_per_element_and_like_simulate_fmu(gemseo_dir):
    s = _f3(gemseo_dir, input=1.5).record("m.output", "m.vector", "m.vector[2]")
    with Master(s) as m:
        r = m.run()
    assert r.columns == ["m.output"] + [f"m.vector[{i}]" for i in range(1, 6)]  # [2] is already in
    ref = fmpy.simulate_fmu(str(gemseo_dir / "FMU3Model.fmu"), stop_time=1.0, output_interval=0.1,
                            start_values={"input": 1.5}, output=["output", "vector"])
    assert np.array_equal(r["m.output"], ref["output"])
    assert np.array_equal(np.column_stack([r[f"m.vector[{i}]"] for i in range(1, 6)]), np.stack(ref["vector"]))


def test_start_values_of_every_kind_reach_the_fmu(gemseo_dir):
    big = 2**60 + 3  # not representable as a float64
    s = _f3(gemseo_dir, int64=big, enumeration="BLUE", string="bar", boolean=False, int32=-5)
    checked = s.check()
    assert checked.starts["m"] == {"int64": big, "enumeration": 3, "string": "bar", "boolean": False, "int32": -5}
    with Master(s) as m:
        m.run(duration=0.1)
        assert m.instances["m"].read(["int64", "enumeration", "string"]) == {
            "int64": big, "enumeration": 3, "string": "bar"}


@pytest.mark.parametrize("start,match", [
    ({"int64": 2**63}, r"'m.int64' = 9223372036854775808: out of the Int64 range"),
    ({"int64": 1.5}, r"Int64 expects an integer"),
    ({"enumeration": "PURPLE"}, r"not an item of Color; items: RED \(1\), GREEN \(2\), BLUE \(3\)"),
    ({"enumeration": 7}, r"= 7: not a value of Color"),
    ({"string": 3}, r"String expects a string"),
    ({"input": [1.0, 2.0]}, r"the variable is a scalar Float64; give one value"),
])
def test_bad_start_values(gemseo_dir, start, match):
    with pytest.raises(SystemDefinitionError, match=match):
        _f3(gemseo_dir, **start).check()


@pytest.mark.parametrize("ref,match", [
    ("m.vector[6]", r"index \[6\] is outside 'vector' of shape \[5\] \(indices are 1-based\)"),
    ("m.vector[0]", r"index \[0\] is outside"),
    ("m.vector[1,1]", r"index \[1,1\] is outside"),
    ("m.output[1]", r"'output' is a scalar, it has no elements"),
    ("m.vektor[1]", r"no variable 'vektor\[1\]'"),
])
def test_bad_element_references(gemseo_dir, ref, match):
    with pytest.raises(SystemDefinitionError, match=match):
        _f3(gemseo_dir).record(ref).check()


def test_array_element_into_a_scalar_input_and_shape_mismatch(gemseo_dir):
    s = System("f3", 0.1, 1.0).add_fmu("a", gemseo_dir / "FMU3Model.fmu").add_fmu("b", gemseo_dir / "FMU3Model.fmu")
    s.connect("a.vector[3]", "b.input").record("b.input", "a.vector[3]")
    with Master(s) as m:
        r = m.run()
    assert np.ptp(r["a.vector[3]"]) > 1.0  # the element changes ...
    assert np.array_equal(r["b.input"], r["a.vector[3]"])  # ... and b's input follows it
    bad = System("f3", 0.1, 1.0).add_fmu("a", gemseo_dir / "FMU3Model.fmu").add_fmu("b", gemseo_dir / "FMU3Model.fmu")
    bad.connect("a.vector", "b.input")
    with pytest.raises(SystemDefinitionError, match=r"shape mismatch, output 'a.vector' has shape \[5\] but input "
                                                    r"'b.input' has shape \[\]"):
        bad.check()
    with pytest.raises(SystemDefinitionError, match=r"a measured signal is one value: map one element, e.g. 'a.vector\[1\]'"):
        System("f3", 0.1, 1.0).add_fmu("a", gemseo_dir / "FMU3Model.fmu").measure("v", "a.vector").check()


def test_clocks_are_refused_naming_what_the_fmu_needs(tmp_path, gemseo_dir, fmu_surgery):
    rewrite, _ = fmu_surgery
    clocked = rewrite(gemseo_dir / "FMU3Model.fmu", tmp_path / "clocked.fmu", xml=lambda t: t.replace(
        '<Float64 name="output" valueReference="3" causality="output"/>',
        '<Clock name="tick" valueReference="20" causality="input" intervalVariability="triggered"/>'
        '<Float64 name="output" valueReference="3" causality="output" clocks="20"/>'))
    assert FmuFile.open(clocked).clock_variables == ["tick"]
    with pytest.raises(SystemDefinitionError, match="instance 'c': the FMU declares clocks \\(tick\\) and needs "
                                                    "clocked event handling, which this master does not support"):
        System("c", 0.1, 1.0).add_fmu("c", clocked).check()


def test_scheduled_execution_is_refused_as_such(tmp_path, gemseo_dir, fmu_surgery):
    rewrite, _ = fmu_surgery
    se = rewrite(gemseo_dir / "FMU3Model.fmu", tmp_path / "se.fmu",
                 xml=lambda t: t.replace("<CoSimulation ", "<ScheduledExecution "))
    with pytest.raises(FmuFileError, match="offers scheduled execution \\(the FMI 3 ScheduledExecution interface\\); "
                                           "this master runs co-simulation and model-exchange FMUs") as info:
        System("s", 0.1, 1.0).add_fmu("s", se).check()
    assert "model-exchange-only" not in str(info.value)
    assert str(info.value).startswith("instance 's': ")
