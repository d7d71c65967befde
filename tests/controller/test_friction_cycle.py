"""The friction limit cycle of paper 1 Sec. VI-G: describing function, the remedy's design, and both
validated on the FMU plant (amplitude and period of the simulated cycle within 30 % of the
prediction, on both motors; no cycle with the remedy)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.design.friction_cycle import (MotorFriction, dead_zone_mean, design_dead_zone,
                                              lowest_stable_gain_scale, predict_limit_cycle, slow_loop_gains)
from controller.design.inner_loop import design_inner_loop
from controller.errors import ControllerError, DesignError
from controller.laws.filters import InnerLoopPid
from controller.laws.robots import Robot2Dof
from controller.registry import make_law, remedy

ROBOT = Robot2Dof()
INNER = (design_inner_loop(ROBOT.J1, ROBOT.v1, ROBOT.gain1), design_inner_loop(ROBOT.J2, ROBOT.v2, ROBOT.gain2))


def motor(i: int, **kw) -> MotorFriction:
    return MotorFriction(inner=INNER[i], coulomb=(ROBOT.coulomb1, ROBOT.coulomb2)[i],
                         resolution=ROBOT.encoder_resolution, sample_time=0.002, name=f"motor {i + 1}", **kw)


def test_harmonic_balance_matches_the_closed_form() -> None:
    m = motor(0)
    lc = predict_limit_cycle(m)
    K_I, P_E = slow_loop_gains(m.inner)
    assert K_I == pytest.approx(m.inner.a0 / m.inner.h)
    d = m.resolution / 2
    b = m.breakaway_V - P_E * d
    assert lc.exists and lc.amplitude_V == pytest.approx(b, rel=1e-6)
    # w Ts << 1: w = 4 d K_I / (pi b), the period pi^2 b / (2 K_I d)
    assert lc.period_s == pytest.approx(math.pi**2 * b / (2 * K_I * d), rel=1e-6)
    assert lc.position_amplitude_rad == pytest.approx(d)
    # halving the gains doubles the period, the amplitude stays the breakaway band
    half = predict_limit_cycle(m, gain_scale=0.5)
    assert half.period_s == pytest.approx(2 * lc.period_s, rel=1e-3)
    # a dead zone wider than the level the stuck motor leaves: no cycle
    assert not predict_limit_cycle(m, dead_zone=m.resolution).exists
    assert predict_limit_cycle(m, dead_zone=0.4 * m.resolution).exists


def test_dead_zone_mean_is_the_expectation_under_gaussian_noise() -> None:
    rng = np.random.default_rng(3)
    n = rng.normal(0.0, 1e-3, 2_000_000)
    for level, width in ((2e-4, 1e-3), (3e-3, 1e-3), (-5e-4, 2e-3)):
        x = level + n
        mc = np.mean(np.where(x > width, x - width, np.where(x < -width, x + width, 0.0)))
        assert dead_zone_mean(level, width, 1e-3) == pytest.approx(mc, abs=3e-6)
    assert dead_zone_mean(2e-4, 1e-3, 0.0) == 0.0 and dead_zone_mean(3e-3, 1e-3, 0.0) == pytest.approx(2e-3)


def test_lowest_stable_gain_scale_bounds_the_conditionally_stable_inner_loop() -> None:
    inner = INNER[0]
    k_lo = lowest_stable_gain_scale(inner)
    base = np.polymul(np.polymul([1.0, 0.0, 0.0], [1.0, inner.h]), [inner.J, inner.v])
    n = np.array([inner.a2 + inner.b2, inner.a1 + inner.b1, inner.a0 + inner.b0])
    roots = lambda k: np.roots(np.polyadd(base, k * inner.gain * n))  # noqa: E731
    assert np.all(roots(1.01 * k_lo).real < 0) and np.any(roots(0.99 * k_lo).real > 0)
    with pytest.raises(DesignError, match="lowest stable scale"):
        design_dead_zone(motor(0), static_error_limit=6e-3, gain_scale=0.5 * k_lo)


def test_the_design_contains_quantisation_and_noise_and_states_its_cost() -> None:
    m = motor(0, slow_gain=0.96, noise_sigma=1.5e-3, noise_command_sigma=0.09)
    d = design_dead_zone(m, static_error_limit=6e-3)
    assert d.dead_zone == pytest.approx(0.96 * m.resolution + 3 * 1.5e-3)
    assert d.gain_scale == pytest.approx(m.breakaway_V / (2 * 3 * 0.09))
    assert d.static_error_bound == pytest.approx(d.dead_zone / 0.96 + m.resolution)
    assert d.meets_limit and d.vanishes and d.without.exists
    assert d.worst_with_remedy.period_s > 3600.0
    tight = design_dead_zone(m, static_error_limit=1e-3)
    assert not tight.meets_limit and any("exceeds the limit" in n for n in tight.notes)
    quiet = design_dead_zone(motor(1), static_error_limit=6e-3)     # no noise: one count is enough
    assert quiet.dead_zone == pytest.approx(ROBOT.encoder_resolution) and not quiet.with_remedy.exists


def test_inner_pid_dead_zone_blocks_only_the_integral_action() -> None:
    plain = InnerLoopPid(INNER[0], 0.002, 1.2)
    same = InnerLoopPid(INNER[0], 0.002, 1.2, dead_zone=0.0, gain_scale=1.0)
    dz = InnerLoopPid(INNER[0], 0.002, 1.2, dead_zone=1e-3)
    outs = []
    for pid in (plain, same, dz):
        pid.step(0.0, 0.0, 0.0)
        outs.append([pid.step(5e-4, 0.0, 0.0) for _ in range(500)])
    assert outs[0] == outs[1]                           # defaults: bit for bit the original PID
    ramp = np.diff(outs[0][100:])                       # the integral keeps ramping on a constant error
    assert np.all(ramp > 0)
    assert np.ptp(outs[2][100:]) < 1e-9                 # inside the dead zone: nothing integrates
    # the proportional and lag parts still act: their DC gain P_E on the error
    assert outs[2][-1] == pytest.approx(slow_loop_gains(INNER[0])[1] * 5e-4, rel=1e-6)
    scaled = InnerLoopPid(INNER[0], 0.002, 1.2, gain_scale=0.5)
    scaled.step(0.0, 0.0, 0.0)
    assert scaled.step(5e-4, 0.0, 0.0) == pytest.approx(0.5 * outs[0][0], rel=1e-12)


def test_make_law_takes_the_remedy_auto_fixed_and_per_motor() -> None:
    auto = make_law("foc", dead_zone="auto")
    designs = remedy("foc")
    assert auto.dead_zone == (designs[0].dead_zone, designs[1].dead_zone)
    assert auto.gain_scale == (designs[0].gain_scale, designs[1].gain_scale)
    assert make_law("foc-dz").dead_zone == auto.dead_zone
    fixed = make_law("foc", dead_zone=1e-3, gain_scale=0.8)
    assert fixed.dead_zone == (1e-3, 1e-3) and fixed.gain_scale == (0.8, 0.8)
    pair = make_law("foc", dead_zone=[1e-3, 2e-3])
    assert pair.dead_zone == (1e-3, 2e-3) and pair.gain_scale == (1.0, 1.0)
    assert make_law("foc").dead_zone == (0.0, 0.0)
    quiet = make_law("foc", dead_zone="auto", dead_zone_noise=[5e-4, 0.0])
    assert quiet.dead_zone[0] == auto.dead_zone[0] and quiet.dead_zone[1] < 1e-4
    mo = make_law("motor-only", dead_zone="auto")       # no outer loop, no noise at the error
    assert mo.dead_zone == (ROBOT.encoder_resolution, ROBOT.encoder_resolution)
    with pytest.raises(ControllerError, match="dead_zone"):
        make_law("foc", dead_zone="wide")
    with pytest.raises(ControllerError, match="one per motor"):
        make_law("foc", dead_zone=[1e-3, 1e-3, 1e-3])


@pytest.fixture(scope="module")
def holds() -> dict:
    from bench.friction_cycle import hold_run

    return {"plain": hold_run("motor-only", 420.0), "remedy": hold_run("motor-only", 420.0, dead_zone="auto")}


@pytest.mark.parametrize("m", [1, 2])
def test_describing_function_predicts_the_simulated_cycle_within_30_percent(holds: dict, m: int) -> None:
    from bench.friction_cycle import measure_cycle

    pred = remedy("motor-only")[m - 1]
    sim = measure_cycle(holds["plain"], m)
    assert len(sim["slips"]) >= 3, sim
    assert sim["amplitude_V"] == pytest.approx(pred.without.amplitude_V, rel=0.3)
    assert sim["period_s"] == pytest.approx(pred.without.period_s, rel=0.3)
    # the measured motor angle toggles by one count around the reference
    assert sim["position_amplitude_rad"] == pytest.approx(pred.without.position_amplitude_rad, rel=0.3)
    # with the remedy the prediction has no cycle, and the plant does not slip any more
    assert not pred.with_remedy.exists
    assert measure_cycle(holds["remedy"], m)["slips"] == []


def test_docs_quote_the_simulated_cycle(holds: dict) -> None:
    """docs/campaign_figures.json (rendered into docs/campaigns.md) holds these runs' figures."""
    import json
    from pathlib import Path

    from bench.friction_cycle import measure_cycle

    data = json.loads((Path(__file__).resolve().parents[2] / "docs" / "campaign_figures.json").read_text())
    for m in (1, 2):
        stored = data["friction"][f"hold motor {m}"]["simulated"]
        sim = measure_cycle(holds["plain"], m)
        assert sim["period_s"] == pytest.approx(stored["period_s"], rel=0.05), "rerun python bench/doc_figures.py"
        assert sim["amplitude_V"] == pytest.approx(stored["amplitude_V"], rel=0.05), "rerun python bench/doc_figures.py"


def test_make_law_refuses_a_remedy_beyond_its_static_error_limit() -> None:
    with pytest.raises(DesignError, match=r"static error bound .* exceeds static_error_limit = 0.001 rad by"):
        make_law("foc", dead_zone="auto", static_error_limit=1e-3)
