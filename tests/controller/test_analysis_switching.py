"""Paper 2 quadratic stability of the switching free/contact system (Theorems 1-2, Fig. 8, Table 3)."""

from __future__ import annotations

import control
import numpy as np
import pytest

from controller.analysis.switching import (closed_loop_stable, max_phase_difference_deg, pairwise_condition,
                                           quadratic_stability_region, table3_check)
from controller.design.force import PAPER2_TABLE1, PAPER2_TABLE3, design_dalpha, design_pd_equivalent
from controller.fractional.approximation import oustaloup


@pytest.fixture(scope="module")
def dalpha():
    return design_dalpha(alpha_decimals=1)


def test_nyquist_stability_agrees_with_an_integer_realisation(dalpha) -> None:
    """Independent check: poles of the closed loop with an Oustaloup realisation of s^0.6."""
    c = control.tf([dalpha.k_f, 0.0], [dalpha.mu**2, 2 * dalpha.mu, 1.0]) * oustaloup(0.6, 1e-2, 1e5, 6)
    m = control.tf([1.0], [dalpha.eps**2, 2 * dalpha.eps, 1.0])
    for K, v in [(0.0, 0.0), (9.91, 0.2), (30.0, 0.0), (100.0, 0.0), (1000.0, 0.0)]:
        cl = control.feedback(c * m * PAPER2_TABLE1.plant_tf(K, v), 1)
        assert closed_loop_stable(dalpha.c_prime_ideal, PAPER2_TABLE1, dalpha.eps, K, v) == bool(
            np.max(cl.poles().real) < 0), (K, v)


def test_pd_with_kp_below_minus_one_is_unstable() -> None:
    pd = design_pd_equivalent()
    assert not closed_loop_stable(pd.c_prime_ideal, PAPER2_TABLE1, 1 / 60, 0.0, 0.0)
    ok = design_pd_equivalent(w_c0=20.0, phi_m_deg=40.0)
    assert closed_loop_stable(ok.c_prime_ideal, PAPER2_TABLE1, 1 / 60, 0.0, 0.0)


def test_table3_passes_theorem1_pairwise(dalpha) -> None:
    res = table3_check(dalpha.c_prime_ideal, PAPER2_TABLE1, dalpha.eps)
    assert res["passes"] and res["all_stable"]
    assert res["max_phase_difference_deg"] < 90.0
    # Fig. 9's three impedances against free motion
    for K, v in [(6.60, 0.16), (8.48, 0.18), (9.91, 0.2)]:
        assert max_phase_difference_deg(dalpha.c_prime_ideal, PAPER2_TABLE1, dalpha.eps, (0, 0), (K, v)) < 90
        assert pairwise_condition(dalpha.c_prime_ideal, PAPER2_TABLE1, dalpha.eps, (0, 0), (K, v)) > 0


def test_region_contains_table3_and_has_a_boundary(dalpha) -> None:
    reg = quadratic_stability_region(dalpha.c_prime_ideal, PAPER2_TABLE1, dalpha.eps,
                                     K_max=20.0, v_max=0.4, n_K=21, n_v=5)
    assert reg.box_ok[0, 0]
    assert reg.all_inside([(K, v) for _, K, v in PAPER2_TABLE3])
    assert reg.contains(0.0, 0.0) and reg.contains(9.91, 0.2)
    assert not reg.contains(20.0, 0.4)            # the region is bounded: Fig. 8
    assert not reg.contains(25.0, 0.1)            # outside the grid -> not verified
    # boxes are nested: a verified box implies its sub-boxes are verified
    for i, j in np.argwhere(reg.box_ok):
        assert reg.box_ok[: i + 1, : j + 1].all()


def test_pd_fails_theorem1() -> None:
    pd = design_pd_equivalent()
    assert not table3_check(pd.c_prime_ideal, PAPER2_TABLE1, 1 / 60)["passes"]
