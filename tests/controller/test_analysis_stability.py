"""Xi (24) eigenvalues of the implemented controllers and the linearised eps bound."""

from __future__ import annotations

import numpy as np
import pytest

from controller.analysis.stability import (closed_loop_poles, dominant_damping_ratio, linear_eps_bound, xi_eigenvalues,
                                          xi_matrix)
from controller.design.outer import design_outer


@pytest.mark.parametrize("name,realisation", [("foc", "invfreqs"), ("foc", "paper-eq66"), ("ioc59", "exact"),
                                              ("pd65", "exact"), ("ioc58", "exact")])
def test_xi_stable(name: str, realisation: str) -> None:
    d = design_outer(name, realisation=realisation if name == "foc" else "invfreqs")
    x = xi_eigenvalues(d.c_prime, d.w2)
    assert x.stable and x.max_real_part < 0
    # Xi's spectrum = roots of s^2 + C'(s) + w^2 (48) for each axis: an independent check
    num, den = d.c_prime.num[0][0], d.c_prime.den[0][0]
    char = np.polyadd(np.polymul([1, 0, d.w2], den), num)
    roots = np.roots(char)
    assert np.max(roots.real) == pytest.approx(x.max_real_part, rel=1e-6, abs=1e-9)
    assert len(x.eigenvalues) == 2 * len(roots)


def test_ioc57_maps_to_velocity_feedback() -> None:
    d = design_outer("ioc57")
    x = xi_eigenvalues(d.c_prime, d.w2)
    assert x.order == 0 and any("D_c1" in n for n in x.notes)
    assert x.max_real_part == pytest.approx(-d.params["K"] / 2)      # s^2 + K s + w^2


def test_xi_structure() -> None:
    d = design_outer("ioc58")
    xi, _ = xi_matrix(d.c_prime, d.w2)
    assert xi.shape == (8, 8)
    np.testing.assert_array_equal(xi[:2, 2:4], np.eye(2))
    np.testing.assert_allclose(xi[2:4, :2], -d.w2 * np.eye(2))


def test_eps_bounds_relative_to_table_iii() -> None:
    """Table III eps* (nonlinear simulations): 0.083, 0.0455, 0.033, 0.083, 0.0741. The linear bound
    is above each of them and above the eps = 1/60 in use, with the same ordering (58) < (57) < (56)."""
    paper = {"ioc57": 0.0455, "ioc58": 0.033, "pd65": 0.083}
    got = {n: linear_eps_bound(design_outer(n).c_prime, design_outer(n).w2) for n in paper}
    foc = design_outer("foc", realisation="paper-eq66")
    got["eq67"] = linear_eps_bound(foc.c_prime, foc.w2)
    for n, e in paper.items():
        assert e < got[n] < 1.35 * e
    assert 0.0741 < got["eq67"] < 1.35 * 0.0741
    assert got["ioc58"] < got["ioc57"] < got["eq67"]
    assert min(got.values()) > 1 / 60
    d = design_outer("ioc58")
    assert np.max(closed_loop_poles(d.c_prime, d.w2, 1.05 * got["ioc58"]).real) > 0


def test_dominant_damping_ratio_of_a_second_order_loop() -> None:
    import control

    K, w2 = 10.0, 215.0
    # C'(s) = K s, no inner-loop lag: s^2 + K s + w2, zeta = K / (2 sqrt(w2))
    assert dominant_damping_ratio(control.tf([K, 0.0], [1.0]), w2, 0.0) == pytest.approx(K / (2 * np.sqrt(w2)))
    # overdamped: no oscillatory pole
    assert np.isnan(dominant_damping_ratio(control.tf([40.0, 0.0], [1.0]), w2, 0.0))


def test_dominant_damping_follows_the_phase_margins() -> None:
    """(56) and (59) are tuned to 70 deg, (57) has 53 deg and (58) 31 deg: the damping is ordered alike."""
    z = {n: dominant_damping_ratio(design_outer(n).c_prime, design_outer(n).w2, 1 / 60)
         for n in ("foc", "ioc57", "ioc58", "ioc59")}
    assert min(z["foc"], z["ioc59"]) > z["ioc57"] > z["ioc58"] > 0
