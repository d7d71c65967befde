"""Closed loop on the FMU plant: the 2-DOF nested-loop laws of paper 1 (Sec. VI-D, VI-E, VI-F, VI-G).

The plant, amplifiers, strain gauges and encoders are the FMUs of the built-in system
``flexlink2dof`` run by the cosim master; the law only sees the encoder angles and the gauge
torques. The true tip angles (``plant.phi1/2``) are used for the checks only.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

cosim_builtin = pytest.importorskip("cosim.builtin")
from cosim.master import Master  # noqa: E402
from cosim.port import LawPort  # noqa: E402

from controller.design.highpass import hpf_steady_attitude_error  # noqa: E402
from controller.laws.robots import Robot2Dof  # noqa: E402
from controller.registry import make_law  # noqa: E402

ROBOT = Robot2Dof()
MOVE_END = 2.0  # default trajectory: (0, 0) -> (0.3, pi/8) rad from 0.5 s to 2.0 s

#: paper 1 Fig. 9 on the azimuth gauge, in tip-angle units: 0.0034 from 0 s, ramp 4 s -> 10 s to 0.045
FIG9 = {
    "sg1.disturbance_unit": 1, "sg1.offset": 0.0034, "sg1.offset_time": 0.0, "sg1.ramp_enabled": True,
    "sg1.ramp_start": 4.0, "sg1.ramp_duration": 6.0, "sg1.ramp_end": 0.045,
}
FRICTION_OFF = {"plant.Gamma_nlc1": 0.0, "plant.Gamma_nlc2": 0.0}


def run(name: str, duration: float, starts: dict | None = None, **law_kwargs):
    """One closed-loop run of law ``name`` from rest on the initial reference; (result, law, tip error)."""
    system = cosim_builtin.builtin_system("flexlink2dof")
    system.settings.stop_time = duration
    # start at rest on the trajectory's initial point phi* = (0, 0): theta2 at the static equilibrium
    system.set_start("plant.theta2_0", math.asin(ROBOT.Kg / ROBOT.Ka))
    for ref, value in {**FRICTION_OFF, **(starts or {})}.items():
        system.set_start(ref, value)
    law = make_law(name, **law_kwargs)
    with Master(system) as master:
        res = master.run(LawPort(law), duration=duration)
    ref = law.trajectory.evaluate(res.time)[:, 0, :]
    err = np.column_stack([res["plant.phi1"] - ref[:, 0], res["plant.phi2"] - ref[:, 1]])
    return res, law, err


def window(res, a: float, b: float) -> np.ndarray:
    return (res.time >= a) & (res.time < b)


@pytest.mark.parametrize("name", ["foc", "ioc59"])
def test_rest_to_rest_settles_without_residual_vibration(name: str) -> None:
    res, law, err = run(name, 5.0)
    assert res.complete
    late = window(res, MOVE_END + 1.0, 5.0)
    for axis in (0, 1):
        e = err[late, axis]
        assert np.max(np.abs(e)) < 1e-4, f"{name}: tip error {np.max(np.abs(e)):.2e} rad on axis {axis + 1}"
        assert np.ptp(res[f"plant.phi{axis + 1}"][late]) < 1e-4, f"{name}: residual vibration on axis {axis + 1}"
    # the move itself was made (not a trivially small reference)
    assert res["plant.phi2"][-1] == pytest.approx(math.pi / 8, abs=1e-4)


def test_motor_control_only_does_not_damp_the_link() -> None:
    # an initial tip deflection of 0.01 rad in azimuth (link damping off): the nested loop with the
    # FOC damps it, motor control alone (u_hat = theta*, no link feedback) leaves it ringing
    initial = {"plant.start_at_equilibrium": False, "plant.phi1_0": 0.01, "plant.phi2_0": 0.0}
    res_m, _, err_m = run("motor-only", 5.0, initial)
    res_f, _, err_f = run("foc", 5.0, initial)
    late = window(res_m, MOVE_END + 1.0, 5.0)
    assert np.ptp(err_m[late, 0]) > 1e-3
    assert np.ptp(err_f[late, 0]) < 1e-4


@pytest.fixture(scope="module")
def fig9_runs() -> dict[str, tuple]:
    return {name: run(name, 14.0, FIG9) for name in ("foc", "ioc59", "pd65")}


def test_fig9_both_reject_the_constant_offset(fig9_runs) -> None:
    for name in ("foc", "ioc59"):
        res, _, err = fig9_runs[name]
        assert res.complete
        before_ramp = window(res, MOVE_END + 1.0, 4.0)   # offset 0.0034 only
        after_ramp = window(res, 12.0, 14.0)             # offset held at 0.045
        assert np.mean(np.abs(err[before_ramp, 0])) < 1e-4, name
        assert np.mean(np.abs(err[after_ramp, 0])) < 1e-4, name


def test_fig9_foc_error_during_the_ramp_is_clearly_smaller_than_59(fig9_runs) -> None:
    ramp = window(fig9_runs["foc"][0], 7.0, 10.0)
    e_foc = np.mean(np.abs(fig9_runs["foc"][2][ramp, 0]))
    e_59 = np.mean(np.abs(fig9_runs["ioc59"][2][ramp, 0]))
    # paper 1 Sec. VI-E: the FOC's |S_phi| rises at 28.8 dB/decade at low frequency, (59)'s at 20
    assert e_foc < 0.5 * e_59, f"ramp error FOC {e_foc:.3g} vs (59) {e_59:.3g} rad"
    assert e_59 > 5e-5  # (59) really is disturbed by the ramp


def test_fig9_pd65_keeps_the_steady_error_its_dc_gain_predicts(fig9_runs) -> None:
    res, law, err = fig9_runs["pd65"]
    w = window(res, MOVE_END + 1.5, 4.0)
    e_sim = float(np.mean(err[w, 0]))
    # linear prediction from the law's own realisation: with C'(0) != 0 the estimate error d1 of
    # (25) leaves e = -d1 C'(0) / (w^2 + C'(0)) (paper 1 (60) at s = 0)
    ss = law.realisations[-1]
    c0 = (ss.C @ np.linalg.solve(np.eye(ss.n) - ss.A, ss.B)).item() + ss.D
    w2 = law.w2_per_target[-1]
    gamma = res["sg1.Gamma_meas"][w] - res["plant.Gamma_coup1"][w]
    d1 = float(np.mean(-gamma / (ROBOT.kappa * np.cos(res["plant.theta2"][w]))))
    e_pred = -d1 * c0 / (w2 + c0)
    assert e_sim == pytest.approx(e_pred, rel=0.1)
    e_foc = np.mean(np.abs(fig9_runs["foc"][2][w, 0]))
    assert abs(e_sim) > 20.0 * e_foc  # the FOC removes it, (65) does not (paper: 6e-3 rad)


def test_hpf_scheme_keeps_the_gravity_error_of_63_64() -> None:
    # the 0.5 rad/s high-pass filter removes the gravity torque slowly: look after ~20 s
    res, law, err = run("hpf", 24.0)
    w = window(res, 21.0, 24.0)
    lam = law.static_gains.lambda_pos[1]
    predicted = hpf_steady_attitude_error(math.pi / 8, lam, ROBOT.Ka, ROBOT.Kg)  # phi2* - phi2
    assert float(np.mean(-err[w, 1])) == pytest.approx(predicted, rel=0.05)
    assert abs(predicted) > 0.03  # a large error (paper: 0.0443 rad, 22 mm), unlike the FOC's
    assert np.max(np.abs(err[w, 0])) < 2e-3  # the azimuth has no gravity error


def test_foc_with_coulomb_friction_stays_stable_and_close() -> None:
    # friction on (Table I: V_nlc n K_m = 0.144 / 0.126 N m): paper 1 Sec. VI-G reports a small
    # residual (sawtooth) vibration but a stable, precise positioning
    res, _, err = run("foc", 5.0, {"plant.Gamma_nlc1": 0.48 * 0.3, "plant.Gamma_nlc2": 0.42 * 0.3})
    assert res.complete
    late = window(res, MOVE_END + 1.0, 5.0)
    assert np.max(np.abs(err[late])) < 2e-3


def test_gauge_noise_in_the_command_foc_vs_comparators() -> None:
    # paper 1 Sec. VI-E/G: the FOC's command carries slightly less sensor noise than (59)'s, the ideal
    # derivative (57) amplifies it several times (it saturated the real motor)
    noise = {"sg1.noise_type": 1, "sg1.noise_sigma": 5e-4, "sg1.seed": 3,
             "sg2.noise_type": 1, "sg2.noise_sigma": 5e-4, "sg2.seed": 4}
    std = {}
    for name in ("foc", "ioc59", "ioc57"):
        res, _, _ = run(name, 5.0, noise)
        std[name] = float(np.std(res["port.q1"][window(res, MOVE_END + 1.0, 5.0)]))
    assert std["foc"] < std["ioc59"]
    assert std["ioc57"] > 3.0 * std["foc"]


def test_controller_is_retuned_for_each_target_attitude() -> None:
    from controller.design.attitude import omega2
    from controller.trajectory import RestToRestTrajectory

    traj = RestToRestTrajectory((0.0, 0.0), [((0.3, math.pi / 8), 0.5, 1.5), ((-0.2, -0.3), 4.0, 1.5)])
    system_law_kwargs = {"trajectory": traj}
    res, law, err = run("foc", 8.0, **system_law_kwargs)
    # D_c0 = w^2(phi20*) I of each move's target (45), computed from the law's robot model
    assert law.w2_per_target == pytest.approx([omega2(p, ROBOT.Ka, ROBOT.Kg) for p in (0.0, math.pi / 8, -0.3)])
    assert law.w2 == pytest.approx(omega2(-0.3, ROBOT.Ka, ROBOT.Kg))
    for a, b in ((3.0, 4.0), (6.5, 8.0)):
        w = window(res, a, b)
        assert np.max(np.abs(err[w])) < 1e-4, f"tip error at rest in [{a}, {b}] s"


def test_linearisation_at_the_reference_angle_as_printed_loses_the_damping() -> None:
    """(16) as printed evaluates mu^-1 at phi*; the derivation ((68)-(70), (74)) at phi. At phi* the
    residual term dmu/dphi (phi - phi*) adds a stiffness ~Ka that moves the link mode onto w_c: the
    response after a fast move rings far longer than with the estimate (our default)."""
    from controller.trajectory import RestToRestTrajectory

    traj = RestToRestTrajectory((0.0, 0.0), [((0.3, math.pi / 8), 0.5, 0.3)])
    res_e, _, err_e = run("foc", 3.0, trajectory=traj)
    res_r, _, err_r = run("foc", 3.0, trajectory=traj, linearisation_angle="reference")
    late = window(res_e, 1.8, 3.0)
    assert np.max(np.abs(err_r[late])) > 10 * np.max(np.abs(err_e[late]))


def test_linearisation_angle_is_checked() -> None:
    from controller.errors import ControllerError

    with pytest.raises(ControllerError, match="linearisation_angle = 'phi'.*'estimate'.*'reference'"):
        make_law("foc", linearisation_angle="phi")
