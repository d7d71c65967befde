"""Physics tests of the FlexLink1DOF plant FMU (paper 2, eqs. (3)-(23)).

Expected values are computed from paper 2's formulas and transfer functions (assembled
independently in ``plant_reference.py``) on the FMU's own parameter values.
"""

from __future__ import annotations

import numpy as np
import pytest

import fmus
from plant_reference import (
    Params1DOF,
    PlantRunner,
    failed_initialization_log,
    impedance_breakpoints,
    torque_to_angles_1dof,
)

MODEL = "FlexLink1DOF"
H = 0.001  # communication step of paper 2 (Ts = 1 ms)
STATE = ["theta_m", "dtheta_m", "theta_l", "dtheta_l"]
CONTACT = ["Gamma_c", "F_contact", "in_contact", "contact_count", "tip_y"]

# paper 2 Table 3 (Gamma_c [N m], K [N/m], v [N s/m]), as an example value of impedance_table
TABLE3 = [(0.067, 6.60, 0.16), (0.076, 7.34, 0.17), (0.101, 8.48, 0.18),
          (0.145, 9.44, 0.19), (0.161, 9.67, 0.19), (0.183, 9.91, 0.20)]
TABLE3_TEXT = "; ".join(" ".join(f"{x:g}" for x in row) for row in TABLE3)


@pytest.fixture(scope="module", params=[2, 3], ids=["fmi2", "fmi3"])
def fmi(request) -> int:
    return request.param


def test_steady_contact_torque_held_motor(fmi: int) -> None:
    params = dict(motors_locked=True, theta_m0=0.35)  # past theta_c = 0.3: pushes into the object
    with PlantRunner(fmus.path(MODEL, fmi=fmi), params, fmi=fmi) as r:
        out = r.run(3000, 2 * H, STATE + CONTACT)
        l, K, c, th_c = (r.get(n) for n in ("l", "K_env", "c", "theta_c"))
    th_l = out["theta_l"][-1]
    expected = K * l**2 * (th_l - th_c)  # steady state of (14)
    assert out["in_contact"][-1] and out["contact_count"][-1] >= 1  # starts inside; may rebound
    assert abs(out["Gamma_c"][-1] - expected) < 1e-9 * abs(expected)
    # and the equilibrium of the spring chain c (th_m - th_l) = K l^2 (th_l - th_c)
    th_l_eq = (c * 0.35 + K * l**2 * th_c) / (c + K * l**2)
    assert abs(th_l - th_l_eq) < 1e-10
    # force on the environment: K l delta in steady state
    assert abs(out["F_contact"][-1] - K * l * (th_l - th_c)) < 1e-9


def test_bounce_gives_separate_contact_intervals(fmi: int) -> None:
    params = dict(Gamma_coul=0.0, K_env=2000.0, v_env=0.01)  # stiff, lightly damped object
    with PlantRunner(fmus.path(MODEL, fmi=fmi), params, fmi=fmi) as r:
        out = r.run(1500, H, STATE + CONTACT, inputs=lambda t: {"tau": 0.3})
        th_c = r.get("theta_c")
    contact = out["in_contact"].astype(int)
    starts = int(np.count_nonzero(np.diff(contact) == 1))
    assert out["contact_count"][-1] >= 2
    assert starts >= 2 and starts <= out["contact_count"][-1]
    # the tip comes back out of the object between contacts, moving fast when it hits
    first = np.argmax(contact)
    assert (out["theta_l"][first:] < th_c).any()
    assert np.max(np.abs(out["dtheta_l"])) > 2.0
    # the environment only pushes
    assert (out["F_contact"] >= 0.0).all()
    assert (out["F_contact"][contact == 0] == 0.0).all()
    assert np.max(out["F_contact"]) > 0.1
    assert np.all(np.diff(out["contact_count"]) >= 0)


def test_free_motion_matches_transfer_functions_9_10(fmi: int) -> None:
    """Torque step with the environment and friction off against paper 2's (9)-(10) with the
    motor (3), assembled with python-control (exact for a piecewise constant torque)."""
    import control

    params = dict(env_enabled=False, Gamma_coul=0.0)
    tau = 0.05
    with PlantRunner(fmus.path(MODEL, fmi=fmi), params, fmi=fmi) as r:
        out = r.run(2000, H, STATE + ["Gamma_c"], inputs=lambda t: {"tau": tau})
        p = Params1DOF(l=r.get("l"), m=r.get("m"), c=r.get("c"), v0_over_m=r.get("v0") / r.get("m"),
                       J=r.get("J"), v=r.get("v"))
    t = out["time"]
    tau_to_thm, tau_to_thl = torque_to_angles_1dof(p)
    u = np.full_like(t, tau)
    thm = control.forced_response(tau_to_thm, T=t, U=u).outputs
    thl = control.forced_response(tau_to_thl, T=t, U=u).outputs
    scale = np.max(np.abs(thm))
    assert np.max(np.abs(out["theta_m"] - thm)) < 1e-10 * scale
    assert np.max(np.abs(out["theta_l"] - thl)) < 1e-10 * scale
    # the link vibrates at the resonance of (9): deflection oscillates around its mean
    defl = out["theta_m"] - out["theta_l"]
    assert np.ptp(defl[1000:]) > 1e-4
    np.testing.assert_allclose(out["Gamma_c"], p.c * defl, rtol=0, atol=1e-15)


@pytest.mark.parametrize("row", range(len(TABLE3)))
def test_impedance_table_interpolation_reproduces_table3(row: int) -> None:
    """Held motor placed so that row i's steady state is the equilibrium: the contact torque
    is Gamma_i and the secant stiffness Gamma_c / (l^2 delta) is K_i."""
    G_i, K_i, _ = TABLE3[row]
    with PlantRunner(fmus.path(MODEL, fmi=2), {}, fmi=2) as probe:
        l, c, th_c = (probe.get(n) for n in ("l", "c", "theta_c"))
    delta = impedance_breakpoints(TABLE3, l)[row]
    th_m0 = th_c + delta + G_i / c
    params = dict(motors_locked=True, theta_m0=th_m0, impedance_table=TABLE3_TEXT, impedance_mode=0)
    with PlantRunner(fmus.path(MODEL, fmi=2), params, fmi=2) as r:
        out = r.run(3000, 2 * H, STATE + CONTACT)
    Gc = out["Gamma_c"][-1]
    K_eff = Gc / (l**2 * (out["theta_l"][-1] - th_c))
    assert abs(Gc / G_i - 1) < 1e-6
    assert abs(K_eff / K_i - 1) < 1e-6


def test_impedance_table_piecewise_constant_switches_models() -> None:
    """impedance_mode = 1: between rows 3 and 4 the environment is row 3's model."""
    with PlantRunner(fmus.path(MODEL, fmi=2), {}, fmi=2) as probe:
        l, c, th_c = (probe.get(n) for n in ("l", "c", "theta_c"))
    b = impedance_breakpoints(TABLE3, l)
    K3 = TABLE3[2][1]
    delta = 0.5 * (b[2] + b[3])
    th_m0 = th_c + delta + K3 * l**2 * delta / c
    params = dict(motors_locked=True, theta_m0=th_m0, impedance_table=TABLE3_TEXT, impedance_mode=1)
    with PlantRunner(fmus.path(MODEL, fmi=2), params, fmi=2) as r:
        out = r.run(3000, 2 * H, STATE + CONTACT)
    K_eff = out["Gamma_c"][-1] / (l**2 * (out["theta_l"][-1] - th_c))
    assert abs(K_eff / K3 - 1) < 1e-6
    assert abs(out["theta_l"][-1] - th_c - delta) < 1e-9


@pytest.mark.parametrize("table, row", [
    ("0.067 6.60 0.16; 0.076 abc 0.17", 2),
    ("0.067 6.60", 1),
    ("0.067 6.60 0.16 4", 1),
    ("0.067 6.60 0.16; 0.05 7.34 0.17", 2),   # penetration not increasing
    ("0.067 -6.60 0.16", 1),
])
def test_malformed_impedance_table_names_row(table: str, row: int) -> None:
    log = failed_initialization_log(fmus.path(MODEL, fmi=2), dict(impedance_table=table))
    assert f"row {row}" in log and "impedance_table" in log and "Gamma_c K v" in log, log


def test_coulomb_holds_motor_below_breakaway_and_slides_above() -> None:
    with PlantRunner(fmus.path(MODEL, fmi=2), dict(env_enabled=False), fmi=2) as r:
        bk = r.get("Gamma_coul") * r.get("breakaway_ratio")
        held = r.run(500, H, STATE + ["stuck"], inputs=lambda t: {"tau": 0.9 * bk})
        slide = r.run(200, H, STATE + ["stuck"], inputs=lambda t: {"tau": 1.1 * bk})
    assert held["stuck"].all() and (held["theta_m"] == 0.0).all() and (held["theta_l"] == 0.0).all()
    assert not slide["stuck"][1:].any() and slide["theta_m"][-1] > 1e-3


def test_contact_onset_is_located_in_time() -> None:
    """The hybrid trajectory through a contact onset matches the exact piecewise-affine
    solution (matrix exponentials, onset time by root finding): an onset handled only at the
    end of an integration step would leave a velocity error ~ v l ddelta / m * dt ~ 1e-1."""
    from scipy.optimize import brentq

    from plant_reference import affine_1dof, propagate_affine

    tau = 0.05
    with PlantRunner(fmus.path(MODEL, fmi=2), dict(Gamma_coul=0.0), fmi=2) as r:
        out = r.run(1500, H, STATE + CONTACT, inputs=lambda t: {"tau": tau})
        p = Params1DOF(l=r.get("l"), m=r.get("m"), c=r.get("c"), v0_over_m=r.get("v0") / r.get("m"),
                       J=r.get("J"), v=r.get("v"))
        K, v_env, th_c = r.get("K_env"), r.get("v_env"), r.get("theta_c")
    t = out["time"]
    k = int(np.argmax(out["in_contact"]))
    assert k > 0, "no contact"
    A0, b0 = affine_1dof(p, tau)
    x0 = np.zeros(4)
    t1 = brentq(lambda s: propagate_affine(A0, b0, x0, s)[2] - th_c, t[k - 1], t[k], xtol=1e-15)
    x1 = propagate_affine(A0, b0, x0, t1)
    A1, b1 = affine_1dof(p, tau, K, v_env, th_c)
    checked = 0
    for j in range(k, len(t)):
        x = propagate_affine(A1, b1, x1, t[j] - t1)
        if x[2] - th_c <= 0 or K * (x[2] - th_c) + v_env * x[3] <= 0:
            break  # the first contact interval (force active) ends: stop comparing
        fmu = np.array([out[n][j] for n in STATE])
        assert np.max(np.abs(fmu - x)) < 1e-8, (t[j], fmu - x)
        checked += 1
    assert checked > 20
