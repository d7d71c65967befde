"""Algebraic loops between FMUs: refused by default, iterated with loops = "solve"."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cosim.errors import AlgebraicLoopError
from cosim.loops import FIXED_POINT_ITERATIONS, MAX_ITERATIONS, LoopError, LoopSolver
from cosim.master import Master
from cosim.port import OpenLoopPort
from cosim.system import System

pytestmark = pytest.mark.usefixtures("both_engines")  # every test on the kernel and the Python path


def _two_adds(gemseo_dir, k1a: float, k1b: float, loops: str = "solve", **kw) -> System:
    """a.y = k1a * b.y + 1 (a.u2 = 1, k2 = 1) and b.y = k1b * a.y: a loop of direct feedthrough."""
    s = System("loop", 0.01, 0.2, loops=loops, **kw)
    s.add_fmu("a", gemseo_dir / "add.fmu", start={"add.k1": k1a, "add.k2": 1.0, "u2": 1.0})
    s.add_fmu("b", gemseo_dir / "add.fmu", start={"add.k1": k1b, "add.k2": 0.0})
    s.connect("a.y", "b.u1").connect("b.y", "a.u1")
    s.record("a.y", "b.y")
    return s


def test_loop_refused_by_default_with_the_way_out(gemseo_dir):
    with pytest.raises(AlgebraicLoopError, match=r"a\.y -> b\.u1 -> b\.y -> a\.u1 -> a\.y.*loops = \"solve\""):
        _two_adds(gemseo_dir, 0.5, 0.5, loops="refuse").check()


@pytest.mark.parametrize("k1a,k1b", [(0.5, 0.5), (2.0, 1.5), (-3.0, 0.9)])
def test_linear_loop_solved_at_every_point(tmp_path, gemseo_dir, k1a, k1b):
    # a = k1a * k1b * a + 1  ->  a = 1 / (1 - k1a k1b); plain fixed-point iteration diverges when
    # |k1a k1b| > 1 (the 2nd and 3rd cases): the relaxation / Newton must solve them
    with Master(_two_adds(gemseo_dir, k1a, k1b)) as m:
        assert [lp.members for lp in m.graph.loops] == [("a", "b")]
        r = m.run(out_dir=tmp_path / "run")
    exact = 1.0 / (1.0 - k1a * k1b)
    np.testing.assert_allclose(r["a.y"], exact, rtol=1e-9)
    np.testing.assert_allclose(r["b.y"], k1b * exact, rtol=1e-9)
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    (loop,) = meta["algebraic_loops"]
    assert loop["members"] == ["a", "b"] and loop["iterated"] == ["b.y -> a.u1"]
    assert 0 < loop["iterations"] and loop["max_iterations_at_a_point"] <= MAX_ITERATIONS


def test_loop_without_solution_names_the_loop(tmp_path, gemseo_dir):
    # a = a + 1 has no solution
    with Master(_two_adds(gemseo_dir, 1.0, 1.0)) as m:
        with pytest.raises(LoopError, match=r"algebraic loop between a, b .*did not converge at t = 0 s "
                                            r"after 50 iterations") as info:
            m.run(out_dir=tmp_path / "run")
    assert info.value.result is not None and info.value.saved_to == str(tmp_path / "run")
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["complete"] is False and "did not converge" in meta["failure"]["message"]


def test_loop_tolerance_controls_the_accuracy(gemseo_dir):
    results = {}
    for tol in (1e-3, 1e-12):
        with Master(_two_adds(gemseo_dir, 0.9, 0.9, loop_tolerance=tol)) as m:
            results[tol] = m.run(duration=0.01)["a.y"][0]
    exact = 1.0 / (1.0 - 0.81)
    assert abs(results[1e-12] - exact) <= 1e-11 * exact
    assert abs(results[1e-3] - exact) <= 1e-2 * exact


def test_bad_loop_settings(gemseo_dir):
    from cosim.errors import SystemDefinitionError

    with pytest.raises(SystemDefinitionError, match="loops = 'iterate' unknown"):
        _two_adds(gemseo_dir, 0.5, 0.5, loops="iterate").check()
    with pytest.raises(SystemDefinitionError, match="loop_tolerance = 0 must be a number in"):
        _two_adds(gemseo_dir, 0.5, 0.5, loop_tolerance=0).check()


def test_loop_through_the_controller_cannot_be_solved(gemseo_dir):
    s = System("ctl", 0.01, 0.1, loops="solve").add_fmu("a", gemseo_dir / "add.fmu")
    s.measure("y", "a.y").command("u", "a.u1")
    with pytest.raises(AlgebraicLoopError, match="cannot iterate a controller"):
        s.check()


def test_loop_next_to_a_controller(gemseo_dir):
    """A loop between FMUs fed by the controller: iterated after the controller's command arrives."""
    s = _two_adds(gemseo_dir, 0.5, 0.5)
    s.command("q", "a.u2")
    port = OpenLoopPort(["q"], lambda t: [2.0 + t])
    with Master(s) as m:
        r = m.run(port)
    np.testing.assert_allclose(r["a.y"], (2.0 + r.time) / (1 - 0.25), rtol=1e-9)


# -- the solver alone ---------------------------------------------------------------------------
def _solver(g, n: int, tol: float = 1e-10) -> tuple[LoopSolver, np.ndarray]:
    """A LoopSolver on a fake 'FMU' that maps the bus slots 0..n-1 through g."""
    bus = np.zeros(n)

    def evaluate(_t: float) -> None:
        bus[:] = g(bus.copy())

    return LoopSolver("test loop", [evaluate], bus, list(range(n)), tol), bus


def test_newton_takes_over_when_relaxation_fails():
    # u -> A u + b with A a scaled rotation (spectral radius 1.5, complex eigenvalues): fixed-point
    # iteration diverges and a scalar relaxation cannot fix it in 10 iterations; Newton does.
    th = 2.0
    a = 1.5 * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    b = np.array([1.0, -2.0])
    solver, bus = _solver(lambda u: a @ u + b, 2)
    solver(0.0)
    np.testing.assert_allclose(bus, np.linalg.solve(np.eye(2) - a, b), rtol=1e-9)
    assert solver.newton_iterations >= 1
    assert solver.max_iterations_at_a_point > FIXED_POINT_ITERATIONS


@pytest.mark.parametrize("a", [-3.0, -1.5, 0.5, 2.0, 3.0])
def test_aitken_relaxation_solves_a_scalar_linear_loop_without_newton(a):
    """u -> a u + 1: plain iteration diverges for |a| > 1; Aitken's relaxation is exact for a
    scalar linear map after one secant update (omega = 1 / (1 - a), inside the clip [-2, 2] for
    these gains), so the fixed-point phase converges in at most 3 iterations, to 1 / (1 - a),
    without Newton."""
    solver, bus = _solver(lambda u: a * u + 1.0, 1)
    solver(0.0)
    assert abs(bus[0] - 1.0 / (1.0 - a)) <= 1e-9 * max(1.0, abs(1.0 / (1.0 - a)))
    assert solver.newton_iterations == 0
    assert solver.max_iterations_at_a_point <= 3


def test_cosine_fixed_point_by_iteration():
    solver, bus = _solver(lambda u: np.cos(u), 1)
    solver(0.0)
    assert abs(bus[0] - 0.7390851332151607) <= 1e-10
    assert abs(bus[0] - np.cos(bus[0])) <= 1e-10


def test_non_finite_values_stop_the_iteration():
    solver, _ = _solver(lambda u: u * np.nan, 1)
    with pytest.raises(LoopError, match="non-finite"):
        solver(1.0)
