"""The C step kernel against the Python path (`Master(kernel=False)`, the reference): bit-identical
results for every built-in system, algorithm and FMI version, with and without a controller, and
for what the kernel hands back to Python (model exchange, loops, termination); the same errors."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.builtin import builtin_system
from cosim.errors import StepError
from cosim.master import Master
from cosim.port import OpenLoopPort
from cosim.system import System

pytest.importorskip("fmus")


def _both(system, port_factory=None, **run):
    """Run with the kernel and with the Python path; return both results."""
    out = []
    for kernel in (True, False):
        port = port_factory(system) if port_factory else None
        with Master(system, kernel=kernel) as m:
            out.append(m.run(port, **run))
            assert m.kernel is kernel
        if port is not None:
            port.close()
    return out


def _same(a, b) -> None:
    assert a.columns == b.columns
    assert np.array_equal(a.time, b.time)
    assert np.array_equal(a.data, b.data)
    assert a.exact.keys() == b.exact.keys() and all(np.array_equal(a.exact[c], b.exact[c]) for c in a.exact)
    assert a.termination == b.termination and a.complete == b.complete


def _law_port(system):
    from cosim.scenario import make_port

    return make_port(system)[0]


def _open_port(system):
    return OpenLoopPort(list(system.commands), lambda t: [0.6 * np.sin(5 * t), -0.3][: len(system.commands)],
                        list(system.measured))


@pytest.mark.parametrize("name", ["flexlink2dof", "flexlink1dof"])
@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_builtin_robots_bit_identical_with_the_controller(name, fmi, algorithm):
    s = builtin_system(name, fmi=fmi)
    s.settings.algorithm = algorithm
    a, b = _both(s, _law_port, duration=0.4)
    _same(a, b)
    assert max(np.ptp(a[c]) for c in a.columns if c.startswith("port.")) > 1e-3  # the controller acts


@pytest.mark.parametrize("fmi", [2, 3])
def test_open_loop_port_skip_redundant_and_record_every(fmi):
    s = builtin_system("flexlink2dof", fmi=fmi)
    s.settings.record_every = 3
    for skip in (True, False):
        a, b = _both(s, _open_port, duration=0.3, skip_redundant=skip)
        _same(a, b)
        assert len(a.time) == 51


@pytest.mark.parametrize("fmi", [2, 3])
def test_system_without_controller_runs_whole_chunks_in_c(fmi):
    """The 7-FMU 2-DOF robot open loop (amplifier inputs as start values): no port, the kernel runs
    many steps per call; progress is reported between chunks."""
    s = builtin_system("flexlink2dof", fmi=fmi)
    for sig, ref in list(s.commands.items()):
        s.set_start(ref, 0.6 if sig == "q1" else -0.3)
    s.commands.clear()
    s.measured.clear()
    calls: dict[bool, list[int]] = {True: [], False: []}
    results = []
    for kernel in (True, False):
        with Master(s, kernel=kernel) as m:
            results.append(m.run(duration=1.0, progress=lambda k, n, kernel=kernel: calls[kernel].append(k)))
    a, b = results
    _same(a, b)
    assert calls[True] == calls[False] and len(calls[True]) == 251 and calls[True][-1] == 500
    assert np.ptp(a["plant.phi1"]) > 1e-3


def test_third_party_paths_model_exchange_loops_multirate(gemseo_dir):
    s = System("mix", 0.01, 1.0, loops="solve")
    s.add_fmu("r", gemseo_dir / "ramp.fmu", interface="model-exchange", start={"ramp.startTime": 0.2})
    s.add_fmu("md", gemseo_dir / "Mass_Damper.fmu", interface="model-exchange", solver="euler", step_size=0.001)
    s.add_fmu("ms", gemseo_dir / "MassSpringSystem.fmu", step_size=0.0025)
    s.add_fmu("a", gemseo_dir / "add.fmu", start={"add.k1": 0.5, "add.k2": 1.0})
    s.add_fmu("b", gemseo_dir / "add.fmu", start={"add.k1": 0.5})
    s.connect("r.out", "md.f").connect("md.y", "a.u2").connect("a.y", "b.u1").connect("b.y", "a.u1")
    s.record("md.y", "ms.x1", "a.y", "b.y", "r.out")
    a, b = _both(s)
    _same(a, b)
    np.testing.assert_allclose(a["a.y"], a["md.y"] / 0.75, rtol=1e-9)


def test_types_arrays_and_termination(test_fmu):
    s = System("t", 0.1, 10.0)
    s.add_fmu("st", test_fmu("Stair", 3)).add_fmu("x", test_fmu("AllTypes", 3), start={"UInt64_in": 2**64 - 2})
    s.add_fmu("y", test_fmu("AllTypes", 3))
    for t in ("UInt64", "Int8", "Float32", "Boolean", "Enumeration"):
        s.connect(f"x.{t}_out", f"y.{t}_in").record(f"y.{t}_out")
    s.connect("x.vec_out", "y.vec_in").record("y.vec_out", "st.counter")
    a, b = _both(s)
    _same(a, b)
    assert a.termination["time"] == pytest.approx(8.8) and a["y.UInt64_out"][-1] == 2**64 - 2


@pytest.mark.parametrize("interface", ["co-simulation", "model-exchange"])
def test_termination_reported_the_same(test_fmu, interface):
    s = System("st", 0.1, 10.0).add_fmu("s", test_fmu("Stair", 2), interface=interface).record("s.y")
    a, b = _both(s)
    _same(a, b)
    assert a.termination["instance"] == "s"


def test_failures_raise_the_same_error(gemseo_dir, lowpass_fmu, test_fmu):
    systems = [
        System("fail", 0.01, 1.0).add_fmu("r", gemseo_dir / "ramp.fmu")
        .add_fmu("f", lowpass_fmu, start={"fail_at": 0.5}).connect("r.out", "f.u").record("f.y"),
        System("discard", 0.1, 10.0).add_fmu("s", test_fmu("Stair", 2), start={"discard_time": 2.05,
                                                                             "terminate_time": -1.0}),
    ]
    for s in systems:
        messages = []
        for kernel in (True, False):
            with Master(s, kernel=kernel) as m, pytest.raises(StepError) as info:
                m.run()
            messages.append((str(info.value), info.value.step, info.value.time, len(info.value.result.time)))
        assert messages[0] == messages[1]


def test_controller_exception_passes_through_with_the_results(tmp_path):
    s = builtin_system("flexlink1dof")

    class Boom(OpenLoopPort):
        def exchange(self, t, measured, out):
            if t > 0.05:
                raise ValueError("law blew up")
            out[:] = 0.1

    from cosim.recording import load_run

    runs = []
    for kernel in (True, False):
        with Master(s, kernel=kernel) as m, pytest.raises(ValueError, match="law blew up"):
            m.run(Boom(list(s.commands), lambda t: [0.0], list(s.measured)), duration=0.2,
                  out_dir=tmp_path / str(kernel))
        runs.append(load_run(tmp_path / str(kernel)))
    a, b = runs
    assert not a.complete and a.time[-1] == pytest.approx(0.05) and np.array_equal(a.data, b.data)
    assert a.metadata["interrupted"] == b.metadata["interrupted"]
    assert "law blew up at t = 0.051 s (step 51)" in a.metadata["interrupted"]


def test_without_a_compiler_the_python_path_runs(monkeypatch, caplog):
    import cosim.kernel as kernel_module
    from cosim.kernel_build import KernelUnavailable

    def unavailable():
        raise KernelUnavailable("no C compiler (cc) found to build the step kernel")

    monkeypatch.setattr(kernel_module, "_LIB", [])
    monkeypatch.setattr(kernel_module, "kernel_library", unavailable)
    monkeypatch.setenv("FLEXLINK_KERNEL", "auto")   # the suite's default is "on"
    s = builtin_system("flexlink1dof")
    with Master(s) as m:
        r = m.run(_open_port(s), duration=0.05)
        assert m.kernel is False and r.complete
    assert "running the Python path" in caplog.text
    with Master(s, kernel=True) as m, pytest.raises(KernelUnavailable, match="no C compiler"):
        m.run(_open_port(s), duration=0.05)


@pytest.mark.parametrize("value, expected", [("auto", None), ("on", True), ("OFF", False), (" on ", True)])
def test_kernel_environment_variable_sets_the_default(monkeypatch, value, expected):
    from cosim.kernel_build import kernel_setting

    monkeypatch.setenv("FLEXLINK_KERNEL", value)
    assert kernel_setting(None) is expected
    assert kernel_setting(False) is False and kernel_setting(True) is True   # an explicit choice wins


def test_kernel_environment_variable_typo_names_the_choices(monkeypatch):
    from cosim.errors import CosimError
    from cosim.kernel_build import kernel_setting

    monkeypatch.setenv("FLEXLINK_KERNEL", "yes")
    with pytest.raises(CosimError, match=r"FLEXLINK_KERNEL='yes' is not a kernel setting: use auto \(the default\), "
                                         r"on or off"):
        kernel_setting(None)


def test_struct_layout_matches_the_c_library():
    from cosim.kernel import FlxKernel, FlxOp, layout, load_kernel

    lib = load_kernel()  # raises when the layouts differ
    ours = layout()
    theirs = (__import__("ctypes").c_int64 * len(ours))()
    assert lib.flx_layout(theirs, len(ours)) == len(FlxOp._fields_) + len(FlxKernel._fields_)
    assert list(theirs) == ours
