"""Paper 1 kinematics used by the 2-DOF law: mu (3), mu^-1 (10), tip estimator (11), theta* (15)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.errors import ControllerError
from controller.laws.kinematics import KinematicsError, mu, mu_inverse, theta_star, tip_estimate
from controller.laws.robots import Robot2Dof

ROBOT = Robot2Dof()


def coupling_torques(theta1: float, theta2: float, phi1: float, phi2: float, kappa: float) -> tuple[float, float]:
    """Paper 1 (5), written out independently of the law's code."""
    g1 = kappa * math.sin(theta1 - phi1) * math.cos(theta2) * math.cos(phi2)
    g2 = kappa * (-math.cos(theta1 - phi1) * math.cos(theta2) * math.sin(phi2) + math.cos(phi2) * math.sin(theta2))
    return g1, g2


angles = st.floats(-1.2, 1.2)
deflections = st.floats(-0.3, 0.3)


@settings(max_examples=300, deadline=None)
@given(phi1=angles, phi2=angles, d1=deflections, d2=deflections)
def test_mu_inverse_inverts_mu(phi1: float, phi2: float, d1: float, d2: float) -> None:
    theta1, theta2 = phi1 + d1, phi2 + d2
    if abs(theta2) >= math.pi / 2 - 0.1:
        return
    m1, m2 = mu(theta1, theta2, phi1, phi2)
    t1, t2 = mu_inverse(m1, m2, phi1, phi2)
    assert t1 == pytest.approx(theta1, abs=1e-9)
    assert t2 == pytest.approx(theta2, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(phi1=angles, phi2=angles, m1=st.floats(-0.3, 0.3), m2=st.floats(-0.3, 0.3))
def test_mu_of_mu_inverse_is_identity(phi1: float, phi2: float, m1: float, m2: float) -> None:
    t1, t2 = mu_inverse(m1, m2, phi1, phi2)
    back = mu(t1, t2, phi1, phi2)
    assert back[0] == pytest.approx(m1, abs=1e-9)
    assert back[1] == pytest.approx(m2, abs=1e-9)


def test_mu_inverse_branch_returns_theta_near_phi() -> None:
    # mu1 = 0: theta2 - phi2 = asin(mu2) (the branch with the link bent less than 90 deg)
    t1, t2 = mu_inverse(0.0, 0.2, 0.1, 0.7)
    assert t1 == pytest.approx(0.1)
    assert t2 - 0.7 == pytest.approx(math.asin(0.2))


def test_mu_inverse_refuses_unreachable_input() -> None:
    with pytest.raises(KinematicsError, match="no real solution") as info:
        mu_inverse(0.9, 0.9, 0.0, 0.2)
    assert isinstance(info.value, ControllerError)
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize("deflection", [1e-2, 3e-3, 1e-3])
def test_tip_estimator_matches_inverted_eq5_for_small_deflections(deflection: float) -> None:
    for phi1, phi2 in [(0.0, 0.0), (0.4, 0.3), (-0.5, -0.6), (1.0, 0.8)]:
        for s1, s2 in [(1, 1), (1, -1), (-1, 1), (-0.5, 0.7)]:
            d1, d2 = s1 * deflection, s2 * deflection
            theta1, theta2 = phi1 + d1, phi2 + d2
            g1, g2 = coupling_torques(theta1, theta2, phi1, phi2, ROBOT.kappa)
            e1, e2 = tip_estimate(theta1, theta2, g1, g2, ROBOT.kappa)
            # attitude: (11) inverts (5) to first order, the error is O(d^2)
            assert abs(e2 - phi2) < 3.0 * deflection**2
            # azimuth: (5) has Gamma1 ~ kappa d1 cos(theta2) cos(phi2) but (11) divides by
            # kappa cos(theta2) only, so (11) is first-order exact on the horizontal and carries the
            # relative error (1 - cos phi2) of the azimuth deflection elsewhere (paper: "in the most
            # relevant region of the workspace")
            assert abs(e1 - phi1) <= abs(d1) * (1.0 - math.cos(phi2)) + 3.0 * deflection**2


def test_theta_star_at_rest_is_static_equilibrium() -> None:
    # at rest (15) gives theta1 = phi1, theta2 = phi2 + asin((Kg/Ka) cos phi2) (paper 1 after (44))
    for phi2 in (0.0, math.pi / 8, -0.5):
        t1, t2 = theta_star(ROBOT.Ka, ROBOT.Kg, 0.3, phi2, 0.0, 0.0, 0.0, 0.0)
        assert t1 == pytest.approx(0.3, abs=1e-12)
        assert t2 == pytest.approx(phi2 + math.asin(ROBOT.Kg / ROBOT.Ka * math.cos(phi2)), abs=1e-12)
