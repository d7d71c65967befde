"""Table III of paper 1: margins with and without the fast dynamics, crossover above the resonance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.analysis.frequency import frequency_data, loop_margins, slow_loop
from controller.design.outer import design_outer
from controller.errors import AnalysisError

# name: (phi_m with fast dynamics, w'_c, phi'_m as Table III quotes it = phase margin read at w = 20)
TABLE3 = {"foc": (70.0, 20.76, 106.9), "ioc57": (53.13, 20.63, 90.0), "ioc58": (30.51, 20.62, 67.4),
          "pd65": (70.0, 20.55, 106.9)}


@pytest.mark.parametrize("name", sorted(TABLE3))
def test_table_iii(name: str) -> None:
    phi_m, wc_slow, phi_slow = TABLE3[name]
    d = design_outer(name)
    w_res = math.sqrt(d.w2)
    m = loop_margins(slow_loop(d.c_prime_ideal, d.w2, d.eps), w_min=w_res)
    assert m.w_c == pytest.approx(20.0, rel=1e-6)
    assert m.phi_m_deg == pytest.approx(phi_m, abs=0.02)
    m0 = loop_margins(slow_loop(d.c_prime_ideal, d.w2, 0.0), w_min=w_res, w_at=20.0)
    assert m0.w_c == pytest.approx(wc_slow, rel=0.003)
    assert m0.phase_at_deg == pytest.approx(phi_slow, abs=0.1)
    # the true margin at w'_c is a little lower (the loop's phase falls between 20 and w'_c)
    assert m0.phi_m_deg < m0.phase_at_deg + 1e-9
    assert m0.phi_m_deg == pytest.approx(phi_slow, abs=1.5)


def test_ioc59_reaches_both_specifications() -> None:
    d = design_outer("ioc59")
    m = loop_margins(slow_loop(d.c_prime, d.w2, d.eps), w_min=math.sqrt(d.w2))
    assert (m.w_c, m.phi_m_deg) == pytest.approx((20.0, 70.0), rel=1e-6)


def test_two_crossovers() -> None:
    """Two crossovers (below/above the resonance); the design one is above it, the first one is not."""
    d = design_outer("ioc58")
    m = loop_margins(slow_loop(d.c_prime, d.w2, d.eps), w_min=math.sqrt(d.w2))
    assert len(m.crossovers) == 2
    assert m.crossovers[0] < math.sqrt(d.w2) < m.crossovers[1] == pytest.approx(20.0)
    first = loop_margins(slow_loop(d.c_prime, d.w2, d.eps), w_min=0.0)
    assert first.w_c == pytest.approx(m.crossovers[0]) and first.w_c < 11.0


def test_no_crossover_raises() -> None:
    with pytest.raises(AnalysisError, match="no gain crossover"):
        loop_margins(lambda s: 0.1 / (1 + s), w_min=0.0)


def test_frequency_data() -> None:
    d = design_outer("foc")
    fd = frequency_data(d.c_prime, np.array([1.0, 10.0]), "C'")
    assert fd.magnitude_db.shape == (2,) and fd.phase_deg.shape == (2,)
    assert fd.value[0] == pytest.approx(complex(d.c_prime(1j)))
