"""Definition errors are reported, clearly, before anything runs (TOML and Python builder)."""

from __future__ import annotations

import textwrap

import pytest

from cosim.errors import AlgebraicLoopError, SystemDefinitionError
from cosim.system import System
from cosim.system_toml import dump_system, load_system


def _toml(tmp_path, body: str):
    path = tmp_path / "sys.toml"
    path.write_text(textwrap.dedent(body))
    return path


def test_toml_roundtrip_and_relative_paths(tmp_path, gemseo_dir):
    (tmp_path / "fmus").mkdir()
    for n in ("ramp.fmu", "add.fmu"):
        (tmp_path / "fmus" / n).write_bytes((gemseo_dir / n).read_bytes())
    path = _toml(tmp_path, """
        [system]
        name = "demo"
        step_size = 0.01
        stop_time = 1.0
        algorithm = "jacobi"
        [fmus.r]
        fmu = "fmus/ramp.fmu"
        start = { "ramp.height" = 2.0 }
        [fmus.a]
        fmu = "fmus/add.fmu"
        [fmus.a.start.add]
        k2 = 3.0
        [[connections]]
        from = "r.out"
        to = "a.u1"
        [recording]
        variables = ["a.y", "r.out"]
        every = 2
        """)
    sysdef = load_system(path)
    assert sysdef.components["a"].start == {"add.k2": 3.0}
    assert sysdef.components["r"].start == {"ramp.height": 2.0}
    assert sysdef.settings.record_every == 2 and sysdef.settings.algorithm == "jacobi"
    again = load_system(dump_system(sysdef, tmp_path / "fmus" / "copy.toml"), check=False)
    assert [c.target for c in again.connections] == ["a.u1"]


@pytest.mark.parametrize("body,match", [
    ("[system]\nname='x'\nstep_size=0.01\nstop_time=1\nstep=2\n[fmus.r]\nfmu='R'\n", "unknown key 'step' in \\[system\\]"),
    ("[system]\nname='x'\nstep_size=0.01\nstop_time=1\n[fmus.r]\nfmu='R'\nstrat={}\n", "unknown key 'strat' in \\[fmus.r\\]"),
    ("[system]\nname='x'\nstep_size=0.01\nstop_time=1\n[fmus.r]\nfmu='R'\n[[connections]]\nfrom='a.b'\ntoo='c.d'\n", "unknown key 'too' in connection #1"),
    ("[system]\nname='x'\nstop_time=1\n[fmus.r]\nfmu='R'\n", "needs 'step_size'"),
    ("[system]\nname='x'\nstep_size=0.01\nstop_time=1\n", "no \\[fmus"),
    ("[system]\nname='x'\nstep_size=0.01\nstop_time=1\n[fmus.r]\nfmu='R'\n[extra]\n", "unknown key 'extra' in the top level"),
    ("[system\n", "not valid TOML"),
])
def test_toml_structure_errors(tmp_path, body, match):
    with pytest.raises(SystemDefinitionError, match=match):
        load_system(_toml(tmp_path, body), check=False)


def _base(gemseo_dir) -> System:
    return System("t", 0.01, 1.0).add_fmu("r", gemseo_dir / "ramp.fmu").add_fmu("a", gemseo_dir / "add.fmu")


def test_unknown_variable_names_the_instance_and_suggests(gemseo_dir):
    sysdef = _base(gemseo_dir).connect("r.outt", "a.u1")
    with pytest.raises(SystemDefinitionError, match="instance 'r'.*no variable 'outt'.*did you mean out"):
        sysdef.check()
    with pytest.raises(SystemDefinitionError, match="no instance 'b'"):
        _base(gemseo_dir).connect("r.out", "b.u1").check()
    with pytest.raises(SystemDefinitionError, match="start value 'r.nope'"):
        _base(gemseo_dir).set_start("r.nope", 1.0).check()


def test_causality_errors(gemseo_dir):
    with pytest.raises(SystemDefinitionError, match="'a.u2' has causality input, not output"):
        _base(gemseo_dir).connect("a.u2", "a.u1").check()
    with pytest.raises(SystemDefinitionError, match="'r.out' has causality output, not input"):
        _base(gemseo_dir).connect("a.y", "r.out").check()


def test_float_into_int32_refused(gemseo_dir):
    sysdef = System("t", 0.01, 1.0).add_fmu("r", gemseo_dir / "ramp.fmu").add_fmu("f3", gemseo_dir / "FMU3Model.fmu")
    sysdef.connect("r.out", "f3.int32")
    with pytest.raises(SystemDefinitionError, match="type mismatch.*'r.out' is Float64 but input 'f3.int32' is Int32"):
        sysdef.check()


def test_start_value_types(gemseo_dir):
    f3 = lambda **st: System("t", 0.01, 1.0).add_fmu("f3", gemseo_dir / "FMU3Model.fmu", start=st)  # noqa: E731
    with pytest.raises(SystemDefinitionError, match="Int32 expects an integer"):
        f3(int32=1.5).check()
    with pytest.raises(SystemDefinitionError, match="Boolean expects true/false"):
        f3(boolean=1).check()
    with pytest.raises(SystemDefinitionError, match="expects a number"):
        f3(float64="1").check()
    f3(int32=3, boolean=False, float64=2, string="bar").check()


def test_unit_mismatch_rad_into_newton(tmp_path, gemseo_dir, fmu_surgery):
    rewrite, set_unit = fmu_surgery
    rad = rewrite(gemseo_dir / "ramp.fmu", tmp_path / "ramp_rad.fmu",
                  xml=lambda t: set_unit(t, "out", "rad", 'rad="1"'))
    sysdef = System("t", 0.01, 1.0).add_fmu("r", rad).add_fmu("m", gemseo_dir / "Mass_Damper.fmu").connect("r.out", "m.f")
    with pytest.raises(SystemDefinitionError, match="unit mismatch, output 'r.out' is in rad but input 'm.f' expects N"):
        sysdef.check()


def test_unit_same_base_different_name_accepted(tmp_path, gemseo_dir, fmu_surgery):
    rewrite, set_unit = fmu_surgery
    newton = rewrite(gemseo_dir / "ramp.fmu", tmp_path / "ramp_newton.fmu",
                     xml=lambda t: set_unit(t, "out", "kg.m/s2", 'kg="1" m="1" s="-2"'))
    System("t", 0.01, 1.0).add_fmu("r", newton).add_fmu("m", gemseo_dir / "Mass_Damper.fmu").connect("r.out", "m.f").check()
    torque = rewrite(gemseo_dir / "ramp.fmu", tmp_path / "ramp_nm.fmu",
                     xml=lambda t: set_unit(t, "out", "N.m", 'kg="1" m="2" s="-2"'))
    with pytest.raises(SystemDefinitionError, match="unit mismatch.*N.m.*expects N"):
        System("t", 0.01, 1.0).add_fmu("r", torque).add_fmu("m", gemseo_dir / "Mass_Damper.fmu").connect("r.out", "m.f").check()


@pytest.mark.parametrize("out_unit,out_base,in_unit,in_base,ok", [
    ("rad/s", 'rad="1" s="-1"', "1/s", 's="-1"', False),           # the radian is a base unit here
    ("rad/s", 'rad="1" s="-1"', "rad.s-1", 'rad="1" s="-1"', True),  # same base, other name
    ("rad2", 'rad="2"', "rad", 'rad="1"', False),                   # the exponent counts
    ("mrad", 'rad="1" factor="0.001"', "rad", 'rad="1"', False),      # so does the factor
])
def test_units_with_radian_exponents(tmp_path, gemseo_dir, fmu_surgery, out_unit, out_base, in_unit, in_base, ok):
    rewrite, set_unit = fmu_surgery
    src = rewrite(gemseo_dir / "ramp.fmu", tmp_path / "src.fmu", xml=lambda t: set_unit(t, "out", out_unit, out_base))
    dst = rewrite(gemseo_dir / "add.fmu", tmp_path / "dst.fmu", xml=lambda t: set_unit(t, "u1", in_unit, in_base))
    sysdef = System("t", 0.01, 1.0).add_fmu("r", src).add_fmu("m", dst).connect("r.out", "m.u1")
    if ok:
        sysdef.check()
    else:
        with pytest.raises(SystemDefinitionError, match=f"unit mismatch, output 'r.out' is in {out_unit}"):
            sysdef.check()


def test_input_connected_twice(gemseo_dir):
    sysdef = _base(gemseo_dir).add_fmu("r2", gemseo_dir / "ramp.fmu").connect("r.out", "a.u1").connect("r2.out", "a.u1")
    with pytest.raises(SystemDefinitionError, match="input 'a.u1' is connected twice \\(from r.out and r2.out\\)"):
        sysdef.check()
    sysdef = _base(gemseo_dir).connect("r.out", "a.u1").command("q", "a.u1")
    with pytest.raises(SystemDefinitionError, match="connected twice.*controller command 'q'"):
        sysdef.check()


def test_algebraic_loop_names_fmus_and_variables(gemseo_dir):
    sysdef = (System("t", 0.01, 1.0).add_fmu("a", gemseo_dir / "add.fmu").add_fmu("b", gemseo_dir / "add.fmu")
              .connect("a.y", "b.u1").connect("b.y", "a.u1"))
    with pytest.raises(AlgebraicLoopError, match="algebraic loop between FMU instances a, b") as info:
        sysdef.check()
    assert set(info.value.cycle) >= {"a.y", "b.u1", "b.y", "a.u1"}


def test_algebraic_loop_through_controller(gemseo_dir):
    sysdef = System("t", 0.01, 1.0).add_fmu("a", gemseo_dir / "add.fmu").command("q", "a.u1").measure("y", "a.y")
    with pytest.raises(AlgebraicLoopError, match="through the controller port"):
        sysdef.check()


def test_state_breaks_the_loop(gemseo_dir):
    # MassSpringSubSystem outputs have no direct feedthrough: the feedback is not a loop
    System("t", 0.01, 1.0).add_fmu("s1", gemseo_dir / "MassSpringSubSystem1.fmu").add_fmu(
        "s2", gemseo_dir / "MassSpringSubSystem2.fmu").connect("s1.x1", "s2.x1").connect("s2.x2", "s1.x2").check()


def test_bad_settings(gemseo_dir):
    with pytest.raises(SystemDefinitionError, match="algorithm 'newton' unknown"):
        System("t", 0.01, 1.0, algorithm="newton").add_fmu("r", gemseo_dir / "ramp.fmu").check()
    with pytest.raises(SystemDefinitionError, match="step_size must be > 0"):
        System("t", 0.0, 1.0).add_fmu("r", gemseo_dir / "ramp.fmu").check()
    with pytest.raises(SystemDefinitionError, match="order .* must list every instance"):
        _base(gemseo_dir).copy().__class__("t", 0.01, 1.0, order=["r"]).add_fmu("r", gemseo_dir / "ramp.fmu").add_fmu(
            "a", gemseo_dir / "add.fmu").check()
    with pytest.raises(SystemDefinitionError, match="declared twice"):
        _base(gemseo_dir).add_fmu("r", gemseo_dir / "ramp.fmu")


def test_gauss_seidel_order_breaks_feedback_at_state_outputs(gemseo_dir):
    from cosim.graph import DependencyGraph

    # s2 -> a (add: direct feedthrough) -> s1 -> s2: the cycle must not be broken at s1, whose input
    # comes from a's feedthrough output (it would step with a stale a.y); 'a' and 's2' are fed by states
    sysdef = (System("t", 0.01, 1.0).add_fmu("s1", gemseo_dir / "MassSpringSubSystem1.fmu")
              .add_fmu("a", gemseo_dir / "add.fmu").add_fmu("s2", gemseo_dir / "MassSpringSubSystem2.fmu")
              .connect("s2.x2", "a.u1").connect("a.y", "s1.x2").connect("s1.x1", "s2.x1"))
    order = DependencyGraph(sysdef.check()).gauss_seidel_order
    assert order == ["a", "s1", "s2"]
    explicit = System("t", 0.01, 1.0, order=["s2", "s1", "a"])
    explicit.components = sysdef.components
    explicit.connections = sysdef.connections
    assert DependencyGraph(explicit.check()).gauss_seidel_order == ["s2", "s1", "a"]
