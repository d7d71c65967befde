"""Paper 2 D^alpha controller (70) and its PD equivalent (47) with the existence condition (54)-(55)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.design.force import PAPER2_EQ69, PAPER2_TABLE1, design_dalpha, design_pd_equivalent
from controller.errors import ControllerError, DesignError, NoPDEquivalentError


def test_table1_w0() -> None:
    assert PAPER2_TABLE1.w0 == pytest.approx(14.95, rel=1e-3)


def test_dalpha_reproduces_eq70() -> None:
    d = design_dalpha()
    assert d.alpha == pytest.approx(1.6, rel=0.01)
    r = design_dalpha(alpha_decimals=1)           # the paper printed alpha = 1.6 and k_f with it
    assert r.alpha == 1.6
    assert r.k_f == pytest.approx(0.018, rel=0.01)
    # with the identified w0 = 14.1 of (69) the same rule gives k_f ~ 0.020 (FIELD_NOTES)
    assert design_dalpha(w0=14.1, alpha_decimals=1).k_f == pytest.approx(0.0208, rel=0.02)
    assert design_dalpha(robot=PAPER2_EQ69).w0 == 14.1


def test_dalpha_meets_condition_41() -> None:
    d = design_dalpha()
    s = 30j
    loop = d.c_prime_ideal(s) / (1 + s / 60) ** 2 * PAPER2_TABLE1.plant()(s)
    assert loop == pytest.approx(-np.exp(1j * math.radians(60)), rel=1e-10)


def test_no_pd_equivalent_at_paper_specs() -> None:
    pd = design_pd_equivalent()
    assert not pd.exists
    assert pd.k_p < -1
    assert "(54)" in pd.reason and "(55)" in pd.reason
    with pytest.raises(NoPDEquivalentError) as info:
        design_pd_equivalent(strict=True)
    assert isinstance(info.value, DesignError) and isinstance(info.value, ControllerError)
    # (55) restated: k_f w_c0^alpha < -1/cos(pi alpha/2) fails
    d = design_dalpha()
    assert not d.k_f * 30.0**d.alpha < -1 / math.cos(math.pi * d.alpha / 2)


def test_pd_equivalent_exists_for_mild_specs_and_matches_dalpha() -> None:
    pd = design_pd_equivalent(w_c0=20.0, phi_m_deg=40.0)
    d = design_dalpha(w_c0=20.0, phi_m_deg=40.0)
    assert pd.exists
    # (53): same chi -> same frequency response at w_c0 (up to the shared filter)
    assert pd.c_prime_ideal(20j) == pytest.approx(d.c_prime_ideal(20j), rel=1e-10)
    assert pd.k_p == pytest.approx(d.k_f * math.cos(math.pi * d.alpha / 2) * 20.0**d.alpha, rel=1e-10)


def test_errors() -> None:
    with pytest.raises(DesignError, match="not above the link resonance"):
        design_dalpha(w_c0=10.0)
    with pytest.raises(DesignError, match="\\(48\\)"):
        design_dalpha(phi_m_deg=170.0)
