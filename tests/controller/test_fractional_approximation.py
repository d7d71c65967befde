"""Integer-order approximations of s^alpha: Oustaloup, refined Oustaloup, invfreqs-like fit vs (66)."""

from __future__ import annotations

import numpy as np
import pytest

from controller.errors import RealisationError
from controller.fractional.approximation import (PAPER1_EQ66, approximation_error, fit_fractional_power,
                                                 fit_frequency_response, oustaloup, refined_oustaloup)

BAND = np.logspace(0, np.log10(300), 400)
NEAR_WC = np.linspace(10, 40, 100)


def test_published_eq66_quality() -> None:
    """FIELD_NOTES: max ~2 dB / 6.4 deg over [1, 300], < 0.3 dB / 3 deg around w_c."""
    mag, ph = approximation_error(PAPER1_EQ66, 0.44, BAND)
    assert mag == pytest.approx(2.0, abs=0.1) and ph == pytest.approx(6.4, abs=0.2)
    mag, ph = approximation_error(PAPER1_EQ66, 0.44, NEAR_WC)
    assert mag < 0.3 and ph < 3.0


@pytest.mark.parametrize("w_c", [None, 20.0])
def test_fit_is_at_least_as_good_as_eq66(w_c: float | None) -> None:
    fit = fit_fractional_power(0.44, 1.0, 300.0, 3, w_c=w_c)
    mag, ph = approximation_error(fit, 0.44, BAND)
    assert mag < 2.0 and ph < 6.4
    mag, ph = approximation_error(fit, 0.44, NEAR_WC)
    assert mag < 0.3 and ph < 3.0
    assert np.all(np.real(fit.poles()) < 0) and np.all(np.real(fit.zeros()) < 0)


def test_fit_recovers_a_rational_function_exactly() -> None:
    w = np.logspace(-1, 3, 200)
    s = 1j * w
    H = (3 * s**2 + 5 * s + 2) / (s**3 + 4 * s**2 + 6 * s + 4)
    tf = fit_frequency_response(w, H, 2, 3)
    np.testing.assert_allclose(tf.num[0][0], [3, 5, 2], rtol=1e-6)
    np.testing.assert_allclose(tf.den[0][0], [1, 4, 6, 4], rtol=1e-6)


def test_oustaloup_band_edges_and_extension() -> None:
    """A band equal to the band of interest loses ~20 deg at its edges; one decade of margin fixes it."""
    _, ph_tight = approximation_error(oustaloup(0.44, 1.0, 300.0, 3), 0.44, BAND)
    _, ph_wide = approximation_error(oustaloup(0.44, 0.1, 3000.0, 3), 0.44, BAND)
    assert 15.0 < ph_tight < 25.0
    assert ph_wide < 3.0


def test_refined_oustaloup_is_accurate_mid_band() -> None:
    tf = refined_oustaloup(0.44, 0.1, 3000.0, 3)
    mag, ph = approximation_error(tf, 0.44, BAND)
    assert mag < 0.1 and ph < 3.0
    with pytest.raises(RealisationError, match="0 < alpha < 1"):
        refined_oustaloup(1.44, 0.1, 3000.0)


def test_bad_inputs() -> None:
    with pytest.raises(RealisationError):
        oustaloup(0.5, 10.0, 1.0)
    with pytest.raises(RealisationError):
        fit_frequency_response(np.array([1.0, 2.0]), np.array([1.0, 2.0]), 3, 3)
