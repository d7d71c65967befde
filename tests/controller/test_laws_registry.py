"""Controller registry: selection by name, overrides, errors; laws are allocation-free per step."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest

from controller.errors import ControllerError
from controller.law import ControlLaw
from controller.registry import LAWS_2DOF, available, make_law, outer_design
from controller.trajectory import RestToRestTrajectory


def test_available_lists_every_law() -> None:
    assert available() == ["foc", "foc-dz", "ioc57", "ioc58", "ioc59", "pd65", "hpf", "motor-only", "dalpha", "pd"]


@pytest.mark.parametrize("name", available())
def test_every_law_builds_and_implements_the_protocol(name: str) -> None:
    law = make_law(name)
    assert isinstance(law, ControlLaw)
    n_meas, n_cmd = (4, 2) if name in LAWS_2DOF else (2, 1)
    assert len(law.measured) == n_meas and len(law.commands) == n_cmd
    assert law.sample_time == (0.002 if name in LAWS_2DOF else 0.001)


def test_unknown_name_and_keyword_are_refused_with_the_allowed_values() -> None:
    with pytest.raises(ControllerError, match="choose one of foc, foc-dz, ioc57"):
        make_law("lqr")
    with pytest.raises(ControllerError, match=r"unknown parameter\(s\) gain_k.*allowed: phi_m_deg, w_c"):
        make_law("foc", gain_k=3.0)
    with pytest.raises(ControllerError, match="is for the 1dof robot"):
        make_law("dalpha", robot="2dof")
    with pytest.raises(ControllerError, match="unknown robot"):
        make_law("foc", robot="scara")


def test_overrides_reach_the_law() -> None:
    law = make_law("foc", V_s=3.0, sample_time=0.001)
    assert law.robot.V_s == 3.0 and law.sample_time == 0.001
    hpf = make_law("hpf")
    # lambdas computed from (phi_m, w_c) = (70 deg, 20 rad/s): the paper's 136.8 and 18.8
    assert hpf.static_gains.lambda_pos == pytest.approx((136.8, 136.8), abs=0.05)
    assert hpf.static_gains.lambda_vel == pytest.approx((18.8, 18.8), abs=0.05)
    lam60 = make_law("hpf", phi_m_deg=60.0).static_gains.lambda_pos[0]
    assert lam60 == pytest.approx(400 * math.cos(math.radians(60)))


def test_pd_comparator_refuses_specifications_without_a_stabilising_pd() -> None:
    # paper 2: at the D^alpha's (60 deg, 30 rad/s) no PD equivalent exists (Theorem 3, (54))
    with pytest.raises(ControllerError, match=r"\(54\)"):
        make_law("pd", w_c0=30.0)


def _alloc_growth(law, measured: np.ndarray, steps: int = 1000) -> int:
    out = np.zeros(len(law.commands))
    for k in range(200):  # warm-up (first-step priming, caches)
        law.step(k * law.sample_time, measured, out)
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for k in range(200, 200 + steps):
        law.step(k * law.sample_time, measured, out)
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    stats = after.compare_to(before, "filename")
    ignored = ("tracemalloc", "<frozen importlib")
    return sum(s.size_diff for s in stats
               if s.size_diff > 0 and not any(x in str(s.traceback) for x in ignored))


@pytest.mark.parametrize("name", available())
def test_step_does_not_allocate(name: str) -> None:
    # a reference that stays put (an open-loop measurement far from a moving reference would drive
    # mu^-1 out of its domain); the move-switching path is exercised by the closed-loop tests
    traj = RestToRestTrajectory((0.01, 0.0), [((0.02, 0.01), 0.5, 1.0)]) if name in LAWS_2DOF else None
    law = make_law(name, trajectory=traj)
    if name in LAWS_2DOF:
        r = law.robot  # at rest on the initial reference: phi = (0.01, 0), theta2 at equilibrium
        th2 = math.asin(r.Kg / r.Ka)
        meas = np.array([0.01, th2, 0.0, r.kappa * math.sin(th2)])
    else:
        meas = np.array([0.01, 0.001])
    # over 1000 steps (through a small move for the 2-DOF laws) no memory is kept
    growth = _alloc_growth(law, meas)
    assert growth < 2048, f"{name}: {growth} bytes retained over 1000 steps"


def test_reset_gives_bit_identical_reruns() -> None:
    for name in ("foc", "dalpha"):
        law = make_law(name)
        rng = np.random.default_rng(3)
        meas = rng.normal(scale=0.01, size=(500, len(law.measured)))
        runs = []
        for _ in range(2):
            law.reset()
            out = np.zeros(len(law.commands))
            trace = []
            for k, m in enumerate(meas):
                law.step(k * law.sample_time, m, out)
                trace.append(out.copy())
            runs.append(np.array(trace))
        assert np.array_equal(runs[0], runs[1])


def test_a_law_refuses_a_trajectory_near_vertical() -> None:
    from controller.errors import TrajectoryError

    steep = RestToRestTrajectory((0.0, 0.0), [((0.0, 1.47), 0.5, 3.0)])
    with pytest.raises(TrajectoryError, match="Remark 1"):
        make_law("foc", trajectory=steep)
    with pytest.raises(ControllerError, match="2-axis"):
        make_law("foc", trajectory=RestToRestTrajectory((0.0,), [((0.5,), 0.0, 1.0)]))


@pytest.mark.parametrize("name", ["foc", "hpf", "dalpha"])
def test_signals_are_readable_without_allocation(name: str) -> None:
    law = make_law(name)
    meas = np.zeros(len(law.measured))
    out = np.zeros(len(law.commands))
    law.step(0.0, meas, out)
    buf = np.zeros(len(law.signal_names))
    law.read_signals(buf)
    sig = law.signals()
    assert list(sig) == list(law.signal_names)
    assert np.array_equal(buf, np.array(list(sig.values())))
    if name == "dalpha":
        assert sig["stage"] == 1.0


def test_outer_controllers_are_the_printed_ones_tuned_at_zero_attitude() -> None:
    """Sec. VI-D prints (56)-(59) for w^2 = 222.6 (phi20* = 0, (55)); Sec. VI-G keeps C'(s) and only
    moves D_c0 to the target ("for phi20* = pi/8, C(s) = C'(s) + 215.25"). Our w^2 comes from the
    robot model (222.1 at 0, not the rounded 222.6), so the gains agree with the print within 1 %."""
    from controller.design.attitude import omega2
    from controller.laws.robots import Robot2Dof
    from controller.registry import outer_design

    r = Robot2Dof()
    printed = {"foc": ("K", 2.748), "ioc57": ("K", 9.81), "ioc58": ("K", 10.2), "ioc59": ("K", 6.6065)}
    for name, (key, value) in printed.items():
        at_target = outer_design(name, math.pi / 8)
        at_zero = outer_design(name, 0.0)
        assert at_target.params == at_zero.params                          # C'(s) does not follow the target
        assert at_target.params[key] == pytest.approx(value, rel=0.01)
        assert at_target.w2 == pytest.approx(omega2(math.pi / 8, r.Ka, r.Kg))   # D_c0 does
    assert outer_design("foc", 0.0).params["alpha"] == pytest.approx(1.44, abs=0.002)
    assert outer_design("ioc59", 0.0).params["sigma"] == pytest.approx(0.0613, abs=1e-4)
    retuned = outer_design("ioc57", math.pi / 8, design_attitude=None)
    assert retuned.params["K"] > 1.03 * outer_design("ioc57", math.pi / 8).params["K"]
    assert outer_design("hpf", 0.3) is None
    with pytest.raises(ControllerError, match="not a 2-DOF law"):
        outer_design("dalpha", 0.0)


def test_registry_docstring_numbers_are_the_designs() -> None:
    """The module docstring quotes C'(s) of (56)-(59) as deployed: it must not go stale."""
    import re

    import controller.registry as registry
    from controller.design.attitude import omega2
    from controller.laws.robots import Robot2Dof

    doc = " ".join(registry.__doc__.split())
    r = Robot2Dof()
    assert f"w^2 = {omega2(0.0, r.Ka, r.Kg):.1f}" in doc
    m = re.search(r"gives C'\(s\) = ([\d.]+) s\^([\d.]+), ([\d.]+) s, ([\d.]+) s, ([\d.]+) s \(1 \+ ([\d.]+) s\)", doc)
    assert m, doc
    foc, c57, c58, c59 = (registry.outer_design(n, 0.0).params for n in ("foc", "ioc57", "ioc58", "ioc59"))
    quoted = [float(x) for x in m.groups()]
    actual = [foc["K"], foc["alpha"], c57["K"], c58["K"], c59["K"], c59["sigma"]]
    for q, a, text in zip(quoted, actual, m.groups()):
        digits = len(text.split(".")[1]) if "." in text else 0
        assert abs(q - a) <= 0.5 * 10**-digits + 1e-12, (text, a)


def test_realisation_band_and_order_reach_the_law() -> None:
    wide = make_law("foc", realisation="oustaloup", realisation_band=[0.1, 3000.0], realisation_order=9)
    d = outer_design("foc", math.pi / 8, realisation="oustaloup", realisation_band=[0.1, 3000.0],
                     realisation_order=9)
    assert d.realisation_band == (0.1, 3000.0) and d.realisation_order == 9
    default = make_law("foc", realisation="oustaloup")
    # 2 zeros/poles more in R(s): two more states in the deployed C'(z)
    assert wide.realisations[0].n == default.realisations[0].n + 2
    fit5 = make_law("foc", realisation_order=5)
    assert fit5.realisations[0].n == make_law("foc").realisations[0].n + 2
    with pytest.raises(ControllerError, match="odd order"):
        make_law("foc", realisation="oustaloup", realisation_order=8)
    with pytest.raises(ControllerError, match="realisation_band"):
        make_law("foc", realisation_band=[300.0, 1.0])
    with pytest.raises(ControllerError, match="paper-eq66 is the published third-order"):
        make_law("foc", realisation="paper-eq66", realisation_order=5)


def test_command_line_params_reach_make_law() -> None:
    from controller.params import check_law_params, parse_law_params

    params = parse_law_params(["realisation=oustaloup", "realisation_band=[0.1, 3000]", "realisation_order=9",
                               "dead_zone=auto", "gain_scale=0.8"])
    assert params == {"realisation": "oustaloup", "realisation_band": [0.1, 3000], "realisation_order": 9,
                      "dead_zone": "auto", "gain_scale": 0.8}
    law = make_law("foc", **params)
    assert law.gain_scale == (0.8, 0.8) and law.dead_zone[0] > 0
    assert law.realisations[0].n == make_law("foc", realisation="oustaloup").realisations[0].n + 2
    with pytest.raises(ControllerError, match="NAME=VALUE"):
        parse_law_params(["realisation_band"])
    with pytest.raises(ControllerError, match="unknown parameter"):
        check_law_params("foc", {"realisation_bnd": [1, 2]})
