"""Sensitivity functions (60)-(62) and their low-frequency slopes (28.8 / 20 dB per decade)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.analysis.realisation_report import realisation_report
from controller.analysis.sensitivity import low_frequency_slope, paper_band, sensitivities
from controller.design.attitude import PAPER1_EQ55
from controller.design.outer import design_outer


def test_band() -> None:
    lo, hi = paper_band(2e-3)
    assert lo == pytest.approx(math.pi / 20.0) and hi == pytest.approx(math.pi / 2e-3)


def test_slopes() -> None:
    foc = design_outer("foc")
    ioc = design_outer("ioc59")
    assert low_frequency_slope(foc.c_prime_ideal, foc.w2) == pytest.approx(28.8, rel=0.01)
    assert low_frequency_slope(ioc.c_prime, ioc.w2) == pytest.approx(20.0, rel=0.01)
    assert low_frequency_slope(foc.c_prime_ideal, foc.w2, which="s_u1") == pytest.approx(28.8, rel=0.01)


def test_foc_rejects_low_frequencies_better_than_ioc59() -> None:
    """Sec. VI-E: |S_phi| lower with (56) than with (59) in most of the band, esp. at low frequency."""
    foc = design_outer("foc")
    ioc = design_outer("ioc59")
    lo, hi = paper_band()
    w = np.logspace(math.log10(lo), math.log10(hi), 2000)
    a = sensitivities(foc.c_prime_ideal, foc.w2, w).magnitude_db()
    b = sensitivities(ioc.c_prime, ioc.w2, w).magnitude_db()
    assert np.mean(a < b) > 0.7
    assert np.all((a < b)[w < 5.0])
    # the paper: (56) is worse only in (7.1, 14.9) rad/s and above 435.5 rad/s; here also in (20, 24) rad/s
    # but by < 0.05 dB (invisible on Fig. 8)
    assert np.all((a < b)[w < 7.0]) and np.all((a > b)[(w > 7.2) & (w < 14.85)])
    assert np.max((a - b)[(w > 15.0) & (w < 100.0)]) < 0.05
    high = w[(a > b) & (w > 100)]
    assert high.min() == pytest.approx(435.5, rel=0.02) and high.max() == pytest.approx(w[-1])


def test_eq61_eq62_relations() -> None:
    d = design_outer("foc", phi20=0.4)
    w = np.array([0.5, 3.0, 40.0])
    s = sensitivities(d.c_prime_ideal, d.w2, w, Ka=PAPER1_EQ55.Ka, Kg=PAPER1_EQ55.Kg, phi20=0.4)
    np.testing.assert_allclose(s.s_u1, ((1j * w) ** 2 + d.w2) / d.w2 * s.s_phi)
    ratio = s.s_u2 / s.s_u1
    assert np.allclose(ratio, ratio[0]) and abs(ratio[0]) < 1.1
    # S_phi and S_u1 almost coincide at low frequency (Sec. VI-E 2))
    s0 = sensitivities(d.c_prime_ideal, d.w2, np.array([1e-3]))
    assert abs(s0.s_u1[0] / s0.s_phi[0]) == pytest.approx(1.0, abs=1e-6)


def test_eq67_error_report_close_to_sec_vi_h() -> None:
    """(67) vs (56): 0.2 deg / -0.1 rad/s and 2 dB in the paper; this code reproduces the same orders."""
    d = design_outer("foc", realisation="paper-eq66")
    rep = realisation_report(d.c_prime_ideal, d.c_prime, d.w2, d.eps)
    assert rep.crossover_error == pytest.approx(-0.1, abs=0.03)
    assert abs(rep.phase_margin_error_deg) < 0.6
    assert rep.max_s_phi_error_db == pytest.approx(2.0, abs=0.6)
    assert rep.xi_max_real_part < 0
    assert rep.order == 5


@pytest.mark.parametrize("realisation", ["invfreqs", "oustaloup", "refined-oustaloup"])
def test_our_realisations_error_reports(realisation: str) -> None:
    d = design_outer("foc", realisation=realisation)
    rep = realisation_report(d.c_prime_ideal, d.c_prime, d.w2, d.eps)
    assert abs(rep.phase_margin_error_deg) < 0.5 and abs(rep.crossover_error) < 0.05
    assert rep.max_s_phi_error_db < 3.0
    assert rep.xi_max_real_part < 0
