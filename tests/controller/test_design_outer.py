"""Paper 1 outer-loop designs (56)-(59), (65) computed from (phi_m, w_c) and compared with the paper."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.design.attitude import (PAPER1_EQ55, PAPER1_TABLE2, AttitudeRobot, dc0_matrix,
                                        equilibrium_motor_attitude, omega2, robot_constants)
from controller.design.outer import design_outer
from controller.errors import DesignError


def test_robot_constants_and_eq55() -> None:
    Ka, Kg = robot_constants(0.505, 0.01, 0.5686)
    assert Ka == pytest.approx(0.5686 / (0.01 * 0.505**2))
    assert Kg == pytest.approx(9.81 / 0.505)
    # (55) as printed: 222.6 and 0.0873 -- reproduced from Table II within 0.3 %
    assert PAPER1_TABLE2.w0_sq == pytest.approx(222.6, rel=3e-3)
    assert PAPER1_TABLE2.varpi == pytest.approx(0.0873, rel=3e-3)
    # experiments of Sec. VI-G: C(s) = C'(s) + 215.25 at phi20* = pi/8
    assert PAPER1_EQ55.omega2(math.pi / 8) == pytest.approx(215.25, rel=2e-4)


@pytest.mark.parametrize("phi20", [-1.2, -0.4, 0.0, 0.3927, 1.0])
def test_omega2_equals_both_entries_of_eq43(phi20: float) -> None:
    Ka, Kg = 222.96, 19.43
    th20 = equilibrium_motor_attitude(phi20, Ka, Kg)
    # equilibrium of (1)-(3): Kg cos(phi2) = Ka mu2 with theta1 = phi1
    assert Kg * math.cos(phi20) == pytest.approx(Ka * math.sin(th20 - phi20))
    e1 = Ka * math.cos(th20) / math.cos(phi20)
    e2 = Ka * math.cos(th20 - phi20) - Kg * math.sin(phi20)
    assert omega2(phi20, Ka, Kg) == pytest.approx(e1, rel=1e-12)
    assert omega2(phi20, Ka, Kg) == pytest.approx(e2, rel=1e-12)
    np.testing.assert_allclose(dc0_matrix((0.2, phi20), (0.2, th20), Ka, Kg), e1 * np.eye(2), atol=1e-9 * e1)


def test_foc_tuning_rules_reproduce_eq56() -> None:
    d = design_outer("foc")
    assert d.params["alpha"] == pytest.approx(1.44, abs=0.005)
    assert d.params["K"] == pytest.approx(2.748, rel=0.01)
    # (53) and (54) restated independently
    wc, eps, rho = 20.0, 1 / 60, 0.01
    alpha = (math.radians(70) + 2 * math.atan(rho * wc) + 2 * math.atan(eps * wc)) * 2 / math.pi
    K = (wc**2 - 222.6) * (1 + eps**2 * wc**2) * (1 + rho**2 * wc**2) / wc**alpha
    assert d.params["alpha"] == pytest.approx(alpha, rel=1e-12)
    assert d.params["K"] == pytest.approx(K, rel=1e-12)
    # the design condition L(j wc) = -exp(j phi_m)
    s = 1j * wc
    L = d.c_prime_ideal(s) / ((s * s + d.w2) * (1 + eps * s) ** 2)
    assert L == pytest.approx(-np.exp(1j * math.radians(70)), rel=1e-12)


@pytest.mark.parametrize("name,K_pub", [("ioc57", 9.81), ("ioc58", 10.2), ("ioc59", 6.6065)])
def test_integer_comparators(name: str, K_pub: float) -> None:
    d = design_outer(name)
    assert d.params["K"] == pytest.approx(K_pub, rel=0.01)
    s = 20j
    L = complex(d.c_prime_ideal(s)) / ((s * s + d.w2) * (1 + s / 60) ** 2)
    assert abs(L) == pytest.approx(1.0, rel=1e-12)


def test_ioc59_sigma_and_phase() -> None:
    d = design_outer("ioc59")
    assert d.params["sigma"] == pytest.approx(0.0613, rel=0.005)
    s = 20j
    L = complex(d.c_prime(s)) / ((s * s + d.w2) * (1 + s / 60) ** 2)
    assert L == pytest.approx(-np.exp(1j * math.radians(70)), rel=1e-9)


def test_pd65_sign_convention() -> None:
    d = design_outer("pd65")
    assert d.params["Kp"] == pytest.approx(-129.8, rel=0.01)
    assert d.params["Kv"] > 0
    assert d.params["zero_time_constant"] == pytest.approx(0.0606, rel=0.01)
    # the printed form -129.8 (1 - 0.0606 s) / (1 + 0.01 s)^2 has the same frequency response within 1 %
    s = 1j * np.logspace(0, 2.5, 20)
    printed = -129.8 * (1 - 0.0606 * s) / (1 + 0.01 * s) ** 2
    np.testing.assert_allclose(d.c_prime_ideal(s), printed, rtol=0.01)


def test_c_full_and_realisable() -> None:
    d = design_outer("ioc57", phi20=math.pi / 8)
    assert d.w2 == pytest.approx(215.25, rel=2e-4)
    assert complex(d.c_full()(2j)) == pytest.approx(d.params["K"] * 2j + d.w2)
    r = d.realisable(1e-4)
    assert complex(r(20j)) == pytest.approx(d.params["K"] * 20j / (1 + 20e-4j))
    assert any("improper" in n for n in d.notes)
    f = design_outer("foc")
    assert f.realisable(1e-4) is f.c_prime


@pytest.mark.parametrize("realisation", ["invfreqs", "oustaloup", "refined-oustaloup", "paper-eq66"])
def test_foc_realisations_follow_the_ideal_near_crossover(realisation: str) -> None:
    d = design_outer("foc", realisation=realisation)
    s = 1j * np.linspace(10, 40, 30)
    ratio = np.asarray(d.c_prime(s)).ravel() / d.c_prime_ideal(s)
    assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) < 0.5
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 2.5


def test_error_crossover_below_resonance() -> None:
    with pytest.raises(DesignError, match="not above the resonance.*choose w_c >"):
        design_outer("foc", w_c=10.0)


@pytest.mark.parametrize("name,phi", [("foc", 130.0), ("ioc59", 150.0), ("ioc59", 20.0), ("pd65", 160.0)])
def test_error_unreachable_phase_margin(name: str, phi: float) -> None:
    with pytest.raises(DesignError, match="phi_m|sigma"):
        design_outer(name, phi_m_deg=phi)


def test_unknown_names() -> None:
    with pytest.raises(DesignError, match="choose one of"):
        design_outer("lqr")
    with pytest.raises(DesignError, match="choose one of"):
        design_outer("foc", realisation="magic")
    with pytest.raises(DesignError, match="s\\^0.44"):
        design_outer("foc", phi_m_deg=60.0, realisation="paper-eq66")


def test_custom_robot_changes_w2() -> None:
    robot = AttitudeRobot.from_link(0.505, 0.01, 0.5686)
    d = design_outer("foc", robot=robot, phi20=0.5)
    assert d.w2 == pytest.approx(robot.omega2(0.5))
