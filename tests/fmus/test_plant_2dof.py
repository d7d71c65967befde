"""Physics and accuracy tests of the FlexLink2DOF plant FMU (paper 1, eqs. (1)-(6)).

Every expected value is computed: by the sympy-derived oracle in ``plant_reference.py`` and
scipy ``solve_ivp``, or by formulas evaluated on the FMU's own parameter values.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import fmus
from plant_reference import (
    Params2DOF,
    PlantRunner,
    coupling_torques,
    failed_initialization_log,
    equilibrium_theta2,
    payload_energy,
    simulate_2dof,
    small_oscillation_frequency,
    zero_crossing_frequency,
)

MODEL = "FlexLink2DOF"
H = 0.002  # communication step of paper 1 (Ts = 2 ms)
ANGLES = ["phi1", "phi2", "theta1", "theta2"]
STATE = ["phi1", "phi2", "dphi1", "dphi2", "theta1", "theta2", "dtheta1", "dtheta2"]
NO_FRICTION = {"Gamma_nlc1": 0.0, "Gamma_nlc2": 0.0}
VERTICAL = math.pi / 2 - 0.1


def fmu_params(r: PlantRunner) -> Params2DOF:
    """The plant parameters as the FMU reports them."""
    return Params2DOF(**{k: r.get(k) for k in ("l", "m_t", "kappa", "g", "J1", "J2", "v1", "v2")})


@pytest.fixture(scope="module", params=[2, 3], ids=["fmi2", "fmi3"])
def fmi(request) -> int:
    return request.param


@pytest.mark.parametrize("locked", [True, False], ids=["motors_locked", "motors_free"])
def test_free_oscillation_matches_solve_ivp(fmi: int, locked: bool) -> None:
    start = {"theta1_0": 0.2, "theta2_0": 0.3, "phi1_0": 0.1, "phi2_0": 0.15}
    params = dict(NO_FRICTION, start_at_equilibrium=False, motors_locked=locked, **start)
    with PlantRunner(fmus.path(MODEL, fmi=fmi), params, fmi=fmi) as r:
        out = r.run(2500, H, STATE)
        p = fmu_params(r)
    y0 = [start["phi1_0"], start["phi2_0"], 0.0, 0.0, start["theta1_0"], start["theta2_0"], 0.0, 0.0]
    ref = simulate_2dof(p, y0, out["time"], motors_locked=locked)
    deviation = max(np.max(np.abs(out[name] - ref[:, STATE.index(name)])) for name in ANGLES)
    assert deviation < 1e-6, f"max angle deviation from solve_ivp {deviation:.3g} rad"
    # the motion is large and nonlinear, not a trivial rest state
    assert np.ptp(out["phi2"]) > 0.1


@pytest.mark.parametrize("locked", [True, False], ids=["motors_locked", "motors_free"])
def test_link_damping_matches_solve_ivp(fmi: int, locked: bool) -> None:
    """Kelvin-Voigt damping: the FMU against the oracle whose damping rates sympy differentiates;
    every chain-rule term matters (all four angles and their rates move)."""
    td = 0.02
    start = {"theta1_0": 0.2, "theta2_0": 0.3, "phi1_0": 0.1, "phi2_0": 0.15}
    params = dict(NO_FRICTION, start_at_equilibrium=False, motors_locked=locked, link_damping=td, **start)
    with PlantRunner(fmus.path(MODEL, fmi=fmi), params, fmi=fmi) as r:
        out = r.run(600, H, STATE)  # 1.2 s: free motors let the link fall towards the vertical later
        p = fmu_params(r)
    y0 = [start["phi1_0"], start["phi2_0"], 0.0, 0.0, start["theta1_0"], start["theta2_0"], 0.0, 0.0]
    ref = simulate_2dof(p, y0, out["time"], motors_locked=locked, link_damping=td)
    deviation = max(np.max(np.abs(out[name] - ref[:, STATE.index(name)])) for name in STATE)
    assert deviation < 1e-5, f"max state deviation from solve_ivp {deviation:.3g}"
    undamped = simulate_2dof(p, y0, out["time"], motors_locked=locked)
    assert np.max(np.abs(undamped[:, 1] - ref[:, 1])) > 1e-3  # the damping changes the motion


def test_small_oscillation_frequency_eq45() -> None:
    with PlantRunner(fmus.path(MODEL, fmi=2), {}, fmi=2) as probe:
        p = fmu_params(probe)
    th2 = equilibrium_theta2(0.0, p)  # motor attitude holding the tip at phi2 = 0
    amp = 0.005
    params = dict(motors_locked=True, start_at_equilibrium=False, theta1_0=0.0, theta2_0=th2,
                  phi1_0=amp, phi2_0=amp)
    with PlantRunner(fmus.path(MODEL, fmi=2), params, fmi=2) as r:
        out = r.run(2500, H, ["phi1", "phi2"])
    expected = small_oscillation_frequency(p)
    assert 14.8 < expected < 15.0  # paper 1: ~14.9 rad/s
    for name in ("phi1", "phi2"):
        w = zero_crossing_frequency(out["time"], out[name], center=0.0)
        assert abs(w / expected - 1.0) < 0.005, f"{name}: {w:.5f} vs (Ka^2-Kg^2)^(1/4) = {expected:.5f}"


def test_static_equilibrium_with_link_damping() -> None:
    params = dict(motors_locked=True, start_at_equilibrium=False, theta1_0=0.4, theta2_0=0.5,
                  phi1_0=0.45, phi2_0=0.3, link_damping=0.02)
    with PlantRunner(fmus.path(MODEL, fmi=2), params, fmi=2) as r:
        out = r.run(7500, H, STATE)
        p = fmu_params(r)
    phi2 = out["phi2"][-1]
    assert abs(out["dphi2"][-1]) < 1e-9 and abs(out["dphi1"][-1]) < 1e-9  # settled
    assert abs(out["theta2"][-1] - equilibrium_theta2(phi2, p)) < 1e-9
    assert abs(out["phi1"][-1] - out["theta1"][-1]) < 1e-9
    # it actually moved there from a non-equilibrium start
    assert abs(out["phi2"][0] - phi2) > 0.05


def test_start_at_equilibrium_stays_at_rest() -> None:
    params = dict(motors_locked=True, theta1_0=-0.3, theta2_0=0.6)
    with PlantRunner(fmus.path(MODEL, fmi=2), params, fmi=2) as r:
        out = r.run(500, H, STATE)
        p = fmu_params(r)
    assert abs(out["theta2"][0] - equilibrium_theta2(out["phi2"][0], p)) < 1e-12
    assert out["phi1"][0] == -0.3
    assert np.max(np.abs(out["phi2"] - out["phi2"][0])) < 1e-10


def test_equilibrium_from_tip_starts_at_rest_on_the_given_tip_angles() -> None:
    params = dict(motors_locked=True, equilibrium_from_tip=True, phi1_0=0.2, phi2_0=0.0,
                  theta1_0=0.7, theta2_0=-0.4)  # motor start values are overridden
    with PlantRunner(fmus.path(MODEL, fmi=2), params, fmi=2) as r:
        out = r.run(500, H, STATE)
        p = fmu_params(r)
    assert out["phi1"][0] == 0.2 and out["phi2"][0] == 0.0
    assert out["theta1"][0] == 0.2
    assert abs(out["theta2"][0] - equilibrium_theta2(0.0, p)) < 1e-12
    assert np.max(np.abs(out["phi2"])) < 1e-10  # at rest: no sag transient


def test_equilibrium_from_tip_without_equilibrium_is_refused() -> None:
    # a link too soft to hold the payload horizontally: Kg/Ka > 1
    log = failed_initialization_log(fmus.path(MODEL, fmi=2), dict(equilibrium_from_tip=True, kappa=0.01))
    assert "no static equilibrium" in log and "phi2_0" in log


def test_coupling_torques_match_eq5(fmi: int) -> None:
    params = dict(start_at_equilibrium=False, theta1_0=0.1, theta2_0=0.4, phi1_0=0.0, phi2_0=0.2)
    names = STATE + ["Gamma_coup1", "Gamma_coup2", "tip_x", "tip_y", "tip_z"]
    with PlantRunner(fmus.path(MODEL, fmi=fmi), params, fmi=fmi) as r:
        out = r.run(1000, H, names, inputs=lambda t: {"tau1": 0.3 * math.sin(3 * t), "tau2": 0.1})
        p = fmu_params(r)
    G1, G2 = coupling_torques(out["phi1"], out["phi2"], out["theta1"], out["theta2"], p.kappa)
    np.testing.assert_allclose(out["Gamma_coup1"], G1, rtol=0, atol=1e-14)
    np.testing.assert_allclose(out["Gamma_coup2"], G2, rtol=0, atol=1e-14)
    tip = p.l * np.stack([np.cos(out["phi2"]) * np.cos(out["phi1"]),
                          np.cos(out["phi2"]) * np.sin(out["phi1"]), np.sin(out["phi2"])])
    np.testing.assert_allclose(np.stack([out["tip_x"], out["tip_y"], out["tip_z"]]), tip, atol=1e-15)
    assert np.ptp(G1) > 0.01  # torques actually vary


def test_payload_energy_conserved_motors_locked() -> None:
    params = dict(motors_locked=True, start_at_equilibrium=False, theta1_0=0.3, theta2_0=0.4,
                  phi1_0=0.1, phi2_0=0.2)
    with PlantRunner(fmus.path(MODEL, fmi=2), params, fmi=2) as r:
        out = r.run(2500, H, STATE)
        p = fmu_params(r)
    E = payload_energy(p, out["phi1"], out["phi2"], out["dphi1"], out["dphi2"], out["theta1"], out["theta2"])
    drift = np.max(np.abs(E - E[0])) / abs(E[0])
    assert drift < 1e-8, f"relative energy drift {drift:.3g}"
    # the energy is exchanged between kinetic and potential parts (a real oscillation)
    T = 0.5 * p.m_t * p.l**2 * (out["dphi2"] ** 2 + np.cos(out["phi2"]) ** 2 * out["dphi1"] ** 2)
    assert np.max(T) > 0.01 * abs(E[0]), (np.max(T), E[0])


# ---- Coulomb friction ----------------------------------------------------------------------


@pytest.mark.parametrize("ratio", [1.0, 1.5])
def test_coulomb_holds_below_breakaway_bit_for_bit(ratio: float) -> None:
    params = dict(theta1_0=0.2, theta2_0=0.3, breakaway_ratio1=ratio, breakaway_ratio2=ratio)
    with PlantRunner(fmus.path(MODEL, fmi=2), params, fmi=2) as r:
        bk1 = ratio * r.get("Gamma_nlc1")
        out = r.run(500, H, ["theta1", "theta2", "dtheta1", "stuck1", "stuck2", "Gamma_coup1"],
                    inputs=lambda t: {"tau1": 0.95 * bk1})
    assert out["stuck1"].all() and out["stuck2"].all()
    assert (out["theta1"] == 0.2).all() and (out["theta2"] == 0.3).all()  # exactly, bit for bit
    assert (out["dtheta1"] == 0.0).all()


@pytest.mark.parametrize("ratio", [1.0, 1.5])
def test_coulomb_slides_above_breakaway(ratio: float) -> None:
    params = dict(theta1_0=0.2, theta2_0=0.3, breakaway_ratio1=ratio)
    with PlantRunner(fmus.path(MODEL, fmi=2), params, fmi=2) as r:
        bk1 = ratio * r.get("Gamma_nlc1")
        out = r.run(100, H, ["theta1", "dtheta1", "stuck1"], inputs=lambda t: {"tau1": 1.05 * bk1})
    assert not out["stuck1"][1:].any()
    assert out["dtheta1"][1] > 0.0 and out["theta1"][-1] > 0.2 + 1e-4


def test_coulomb_slow_reversal_has_few_transitions() -> None:
    """A slow sinusoidal torque sweeps through both breakaway levels: the motor sticks and
    slips a small, finite number of times, without chattering."""
    params = dict(theta1_0=0.0, theta2_0=0.3)
    with PlantRunner(fmus.path(MODEL, fmi=2), params, fmi=2) as r:
        out = r.run(2000, H, ["theta1", "dtheta1", "stuck1"],
                    inputs=lambda t: {"tau1": 0.3 * math.sin(2 * math.pi * 0.25 * t)})
    stuck = out["stuck1"].astype(int)
    transitions = int(np.count_nonzero(np.diff(stuck)))
    assert 2 <= transitions <= 20, transitions
    assert stuck.any() and not stuck.all()
    # while stuck the velocity is exactly zero
    assert (out["dtheta1"][out["stuck1"]] == 0.0).all()
    # no sign flicker of the velocity while slipping
    moving = out["dtheta1"][np.abs(out["dtheta1"]) > 0]
    flips = int(np.count_nonzero(np.diff(np.sign(moving))))
    assert flips <= 10, flips


# ---- singular configuration, state handling --------------------------------------------------


def test_vertical_configuration_is_an_error_not_nan(fmi: int) -> None:
    from fmpy.fmi1 import FMICallException

    with PlantRunner(fmus.path(MODEL, fmi=fmi), dict(NO_FRICTION, theta2_0=1.0), fmi=fmi) as r:
        values = []
        with pytest.raises(FMICallException):
            for _ in range(5000):
                r.set("tau2", 0.5)  # drive the attitude joint up
                r.step(H)
                values.append([r.get(n) for n in STATE])
        log = " ".join(r.messages)
    assert "vertical" in log and "Remark 1" in log, log
    assert np.isfinite(values).all()
    assert np.max(np.abs(np.asarray(values)[:, [1, 5]])) < VERTICAL


@pytest.mark.parametrize("params, name", [
    (dict(start_at_equilibrium=False, phi2_0=VERTICAL), "phi2_0"),
    (dict(theta2_0=-VERTICAL), "theta2_0"),
])
def test_vertical_start_values_rejected(params: dict, name: str) -> None:
    log = failed_initialization_log(fmus.path(MODEL, fmi=2), params)
    assert "vertical" in log and name in log and "Remark 1" in log, log


def test_reset_and_fmu_state_reproduce_runs_bit_for_bit(fmi: int) -> None:
    params = dict(theta1_0=0.0, theta2_0=0.3, link_damping=0.005)
    torque = lambda t: {"tau1": 0.3 * math.sin(2 * math.pi * 0.5 * t), "tau2": 0.1 * math.cos(5 * t)}
    with PlantRunner(fmus.path(MODEL, fmi=fmi), params, fmi=fmi) as r:
        first = r.run(400, H, STATE + ["stuck1"], inputs=torque)
        r.reset(params)
        second = r.run(400, H, STATE + ["stuck1"], inputs=torque)
        for name in first:
            assert np.array_equal(first[name], second[name]), name
        # get/set FMU state mid-run
        r.reset(params)
        r.run(200, H, [], inputs=torque)
        state = r.fmu.getFMUState()
        t_mid = r.t
        a = r.run(200, H, STATE, inputs=torque)
        r.fmu.setFMUState(state)
        r.t = t_mid
        b = r.run(200, H, STATE, inputs=torque)
        r.fmu.freeFMUState(state)
    for name in STATE:
        assert np.array_equal(a[name], b[name]), name
        assert np.array_equal(a[name], first[name][200:]), name
