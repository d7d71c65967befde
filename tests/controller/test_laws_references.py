"""The control laws against references computed here, independently of the laws' own algebra.

Each test derives its expected values another way than the code under test: the inner PIDs from the
plain Tustin discretisation of ``R1 = N1 / (s (s + h))`` (no partial fractions), the dead zone from its
definition ``DZ(e) = e - dz sign(e)``, the link drift ``P(x)`` of (2) from the Euler-Lagrange equations
of a point mass on a sphere evaluated by finite differences, and the proper ``ioc57`` from ``K s``
times ``1 / (1 + tau s)``. (Issue 17: these are the gaps a mutation pass of ``controller/`` found.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from controller.design.inner_loop import design_inner_loop
from controller.fractional.discretisation import zpk_response
from controller.laws.filters import InnerLoopPid
from controller.laws.kinematics import link_drift
from controller.registry import make_law, outer_design

TS = 1e-3
DESIGN = design_inner_loop(6.2e-3, 30.4e-3, 0.3)   # paper 1, motor 1


def _tustin(num: list[float], den: list[float], x: np.ndarray) -> np.ndarray:
    bz, az = signal.bilinear(num, den, fs=1.0 / TS)
    return signal.lfilter(bz, az, x)


@pytest.mark.parametrize("which", ["error", "theta"])
def test_inner_pids_equal_the_tustin_discretisation_of_r1_and_r2(which: str) -> None:
    d = DESIGN
    rng = np.random.default_rng(7)
    x = rng.normal(0.0, 1e-3, 400)
    pid = InnerLoopPid(d, TS, V_s=1e9)
    r1 = ([d.a2, d.a1, d.a0], [1.0, d.h, 0.0])
    r2 = ([d.b2, d.b1, d.b0], [1.0, d.h, 0.0])
    if which == "error":           # theta = 0: q' = R1 e
        got = np.array([pid.step(e, 0.0, 0.0) for e in x])
        want = _tustin(*r1, x)
    else:                          # u_hat = theta: q' = -R2 theta; starts from rest at theta = 0
        x = np.r_[0.0, x]
        got = np.array([pid.step(th, th, 0.0) for th in x])
        want = -_tustin(*r2, x)
    scale = np.max(np.abs(want))
    assert np.max(np.abs(got - want)) < 1e-9 * scale


@pytest.mark.parametrize("e0", [3e-3, -3e-3, 1e-3, -1e-3])
def test_dead_zone_shifts_the_integrated_error_by_its_width(e0: float) -> None:
    dz = 2e-3
    d = DESIGN
    plain = InnerLoopPid(d, TS, V_s=1e9)
    zoned = InnerLoopPid(d, TS, V_s=1e9, dead_zone=dz)
    k = np.arange(1, 201)
    diff = np.array([zoned.step(e0, 0.0, 0.0) - plain.step(e0, 0.0, 0.0) for _ in k])
    dz_e = e0 - dz * math.copysign(1.0, e0) if abs(e0) > dz else 0.0
    # only the integral action c_i / s with c_i = a0 / h sees DZ(e) instead of e (trapezoidal rule)
    c_i = d.a0 / d.h
    want = -c_i * (e0 - dz_e) * TS * (k - 0.5)
    assert np.max(np.abs(diff - want)) < 1e-9 * np.max(np.abs(want))


def _sphere_accelerations(Kg: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``q''`` of a point mass on a sphere (azimuth q0, elevation q1 from the horizontal), free motion.

    ``L = (q1'^2 + cos(q1)^2 q0'^2) / 2 - Kg sin(q1)`` per unit ``m l^2``; Euler-Lagrange
    ``M q'' + (d2L/dqd dq) qd = dL/dq`` with every derivative taken by central differences.
    """
    def lag(qq: np.ndarray, vv: np.ndarray) -> float:
        return 0.5 * (vv[1] ** 2 + math.cos(qq[1]) ** 2 * vv[0] ** 2) - Kg * math.sin(qq[1])

    h = 1e-4
    eye = np.eye(2)

    def dl_dv(qq: np.ndarray, vv: np.ndarray) -> np.ndarray:
        return np.array([(lag(qq, vv + h * e) - lag(qq, vv - h * e)) / (2 * h) for e in eye])

    dl_dq = np.array([(lag(q + h * e, qd) - lag(q - h * e, qd)) / (2 * h) for e in eye])
    mass = np.column_stack([(dl_dv(q, qd + h * e) - dl_dv(q, qd - h * e)) / (2 * h) for e in eye])
    mixed = np.column_stack([(dl_dv(q + h * e, qd) - dl_dv(q - h * e, qd)) / (2 * h) for e in eye])
    return np.linalg.solve(mass, dl_dq - mixed @ qd)


@pytest.mark.parametrize("phi2, dphi1, dphi2", [(0.3, 0.8, -0.5), (-0.6, -1.2, 0.4), (math.pi / 8, 2.0, 1.0)])
def test_link_drift_is_the_sphere_dynamics_of_euler_lagrange(phi2: float, dphi1: float, dphi2: float) -> None:
    Kg = 9.81 / 0.7
    want = _sphere_accelerations(Kg, np.array([0.2, phi2]), np.array([dphi1, dphi2]))
    got = np.array(link_drift(Kg, phi2, dphi1, dphi2))
    assert np.max(np.abs(got - want)) < 1e-5 * max(1.0, np.max(np.abs(want)))


@pytest.mark.parametrize("tau", [1e-3, 2e-3])
def test_proper_ioc57_is_k_s_over_one_plus_tau_s(tau: float) -> None:
    d = outer_design("ioc57", math.pi / 8)
    K = d.params["K"]
    w = np.logspace(-1, 3, 50)
    got = zpk_response(d.realisable_zpk(tau), 1j * w)
    want = K * 1j * w / (1.0 + tau * 1j * w)
    assert np.max(np.abs(got / want - 1.0)) < 1e-9


def test_nested_law_linearises_with_the_sphere_dynamics() -> None:
    """The 2-DOF law's ``u_hat = mu^-1((ddphi* - v - P) / Ka, phi)`` with ``P`` from Euler-Lagrange.

    The tip moves at constant rates (motor ramps, gauges at 0, so ``phi = theta``); after 40 time
    constants of the rate filter its ``dphi`` equals the rates, and ``P`` of the law must equal the
    free accelerations of the point mass on a sphere at that state (Coriolis term included).
    """
    from controller.laws.kinematics import mu_inverse
    from controller.trajectory import RestToRestTrajectory

    phi0, rates = np.array([0.05, math.pi / 8]), np.array([0.4, -0.3])
    law = make_law("foc", trajectory=RestToRestTrajectory(initial=tuple(phi0)))
    out = np.zeros(2)
    ts = law.sample_time
    n = int(round(40 * 0.01 / ts))
    for k in range(n):
        th = phi0 + rates * (k - n + 1) * ts        # reaches phi0 at the last sample: small errors
        law.step(k * ts, np.array([th[0], th[1], 0.0, 0.0]), out)
    sig = law.signals()
    ph = np.array([sig["phi1_est"], sig["phi2_est"]])
    assert ph == pytest.approx(phi0, abs=1e-12)
    p = _sphere_accelerations(law.robot.Kg, ph, rates)
    want = mu_inverse((0.0 - sig["v1"] - p[0]) / law.robot.Ka, (0.0 - sig["v2"] - p[1]) / law.robot.Ka, *ph)
    assert (sig["u_hat1"], sig["u_hat2"]) == pytest.approx(want, abs=1e-7)
