"""Inner-loop pole placement: the published PIDs of paper 1 (R_{1,1} .. R_{2,2}) and paper 2 Table 4."""

from __future__ import annotations

import numpy as np
import pytest

from controller.design.inner_loop import design_inner_loop
from controller.errors import ControllerError, DesignError

# (J, v, published (a2, a1, a0), (b2, b1, b0), h); paper 1 motor 2's a0 printed "79.9 x 10^4" is 7.99e4.
PAPER1_MOTOR1 = (6.2e-3, 30.4e-3, (74.2, 8900.0, 2.67e5), (347.0, 8900.0, 0.0), 235.1)
PAPER1_MOTOR2 = (1.85e-3, 28.5e-3, (22.2, 2664.0, 79.9e3), (89.7, 2664.0, 0.0), 224.6)
PAPER2_TABLE4 = (6.18e-3, 3.04e-2, (74.16, 8899.2, 267000.0), (347.0, 8899.2, 0.0), 235.0)


@pytest.mark.parametrize("case", [PAPER1_MOTOR1, PAPER1_MOTOR2, PAPER2_TABLE4], ids=["R11R21", "R12R22", "table4"])
def test_published_coefficients_within_3_percent(case: tuple) -> None:
    J, v, a_pub, b_pub, h_pub = case
    d = design_inner_loop(J, v, 100 * 0.003, -60.0)
    assert d.h == pytest.approx(h_pub, rel=0.01)
    for got, pub in zip((d.a2, d.a1, d.a0, d.b2, d.b1), a_pub + b_pub[:2]):
        assert got == pytest.approx(pub, rel=0.03)
    assert d.b0 == pytest.approx(0.0, abs=1e-6 * d.a0)


def test_table1_rounded_inertia_of_motor2_is_just_outside_3_percent() -> None:
    """Documented: with Table I's J2 = 1.8e-3 b2 is 86.7 vs 89.7 printed; h = 224.6 implies J2 = 1.85e-3."""
    d = design_inner_loop(1.8e-3, 28.5e-3, 0.3)
    assert abs(d.b2 / 89.7 - 1) > 0.03
    implied_J = 28.5e-3 / (240.0 - 224.6)
    assert implied_J == pytest.approx(1.85e-3, rel=0.01)


def _closed_loop_oracle(d, s: np.ndarray) -> np.ndarray:
    """theta/u_hat of Fig. 2 evaluated pointwise: G R1 / (1 + G (R1 + R2))."""
    G = d.gain / (s * (d.J * s + d.v))
    R1 = (d.a2 * s**2 + d.a1 * s + d.a0) / (s * (s + d.h))
    R2 = (d.b2 * s**2 + d.b1 * s + d.b0) / (s * (s + d.h))
    return G * R1 / (1 + G * (R1 + R2))


@pytest.mark.parametrize("p", [-60.0, -25.0, -150.0])
def test_closed_loop_is_double_pole(p: float) -> None:
    d = design_inner_loop(6.2e-3, 30.4e-3, 0.3, p)
    s = 1j * np.logspace(-1, 3, 50)
    target = 1 / (1 + d.eps * s) ** 2
    np.testing.assert_allclose(_closed_loop_oracle(d, s), target, rtol=1e-9)
    cl = d.closed_loop()
    np.testing.assert_allclose(np.asarray(cl(s)).ravel(), target, rtol=1e-9)
    assert d.eps == pytest.approx(-1 / p)
    np.testing.assert_allclose(np.roots(cl.den[0][0]), [p, p], rtol=1e-5)


def test_r1_r2_transfer_functions() -> None:
    d = design_inner_loop(6.2e-3, 30.4e-3, 0.3)
    s = 3j
    assert complex(d.r1()(s)) == pytest.approx((d.a2 * s**2 + d.a1 * s + d.a0) / (s * (s + d.h)))
    assert complex(d.r2()(s)) == pytest.approx((d.b2 * s**2 + d.b1 * s) / (s * (s + d.h)))


@pytest.mark.parametrize("kwargs", [dict(J=-1.0, v=0.03, gain=0.3), dict(J=6e-3, v=0.03, gain=0.3, p=10.0),
                                    dict(J=6e-3, v=10.0, gain=0.3, p=-60.0)])
def test_bad_inputs_raise_design_error(kwargs: dict) -> None:
    with pytest.raises(DesignError) as info:
        design_inner_loop(**kwargs)
    assert isinstance(info.value, ControllerError) and isinstance(info.value, ValueError)
