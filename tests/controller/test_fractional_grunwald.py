"""Grunwald-Letnikov D^alpha with short memory (paper 2 (72)-(73)) and its DC-gain pitfall."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import binom

from controller.errors import RealisationError
from controller.fractional.grunwald import GrunwaldLetnikovFilter, gl_weights


def test_weights_are_signed_binomials() -> None:
    w = gl_weights(1.44, 30)
    n = np.arange(30)
    np.testing.assert_allclose(w, (-1.0) ** n * binom(1.44, n), rtol=1e-10, atol=1e-14)


def test_truncated_kernel_dc_gain_is_reported() -> None:
    f = GrunwaldLetnikovFilter(1.44, 1e-3, 500)
    assert f.dc_gain == pytest.approx(-0.75, abs=0.01)
    # a constant input gives a constant output dc_gain * x (no start-up kick thanks to prefill)
    y = [f.step(2.0) for _ in range(10)]
    np.testing.assert_allclose(y, 2.0 * f.dc_gain, rtol=1e-9)
    g = GrunwaldLetnikovFilter(1.44, 1e-3, 500, remove_dc=True)
    assert g.dc_gain == pytest.approx(0.0, abs=1e-9)
    assert g.truncation_dc_gain == pytest.approx(f.dc_gain)
    assert abs(g.step(2.0)) < 1e-8


def test_start_up_kick_without_prefill() -> None:
    f = GrunwaldLetnikovFilter(1.44, 1e-3, 500, prefill=False)
    assert f.step(1.0) == pytest.approx(1e-3 ** -1.44)


def test_derivative_of_smooth_signals() -> None:
    """D^1 of a ramp is its slope; D^alpha of t^2 is 2 t^(2-alpha)/Gamma(3-alpha) (long memory)."""
    ts = 1e-3
    d1 = GrunwaldLetnikovFilter(1.0, ts, 50)
    out = [d1.step(3.0 * k * ts) for k in range(200)]
    assert out[-1] == pytest.approx(3.0, rel=1e-9)
    alpha = 0.6
    f = GrunwaldLetnikovFilter(alpha, ts, 3000, prefill=False)
    t = np.arange(2001) * ts
    y = [f.step(tk**2) for tk in t]
    exact = 2 * t[-1] ** (2 - alpha) / math.gamma(3 - alpha)
    assert y[-1] == pytest.approx(exact, rel=5e-3)


def test_reset_gives_bit_identical_rerun() -> None:
    f = GrunwaldLetnikovFilter(1.6, 1e-3, 500)
    x = np.sin(np.arange(1200) * 0.01)
    a = [f.step(v) for v in x]
    f.reset()
    b = [f.step(v) for v in x]
    assert a == b
    f.reset(0.5)
    assert f.step(0.5) == pytest.approx(0.5 * f.dc_gain)


def test_frequency_response_approaches_jw_alpha() -> None:
    f = GrunwaldLetnikovFilter(1.6, 1e-3, 500)
    w = np.array([30.0, 100.0])
    ratio = f.frequency_response(w) / (1j * w) ** 1.6
    assert np.all(np.abs(np.abs(ratio) - 1) < 0.1)


def test_bad_arguments() -> None:
    with pytest.raises(RealisationError):
        GrunwaldLetnikovFilter(1.6, 0.0)
    with pytest.raises(RealisationError):
        GrunwaldLetnikovFilter(1.6, 1e-3, memory=0)


def test_grunwald_error_report_for_eq70() -> None:
    from controller.analysis.realisation_report import grunwald_report
    from controller.design.force import design_dalpha

    d = design_dalpha(alpha_decimals=1)
    rep = grunwald_report(d, 1e-3, 500)
    assert rep.dc_gain == pytest.approx(-0.82, abs=0.01)
    # near the crossover the GL operator follows (j w)^1.6; the backward difference lags ~alpha w Ts / 2
    assert rep.crossover_magnitude_error_db < 0.5
    assert rep.crossover_phase_error_deg == pytest.approx(math.degrees(1.6 * 90 * 1e-3 / 2), rel=0.1)
    assert -2.0 < rep.phase_margin_error_deg < 0.0 and abs(rep.crossover_error) < 0.1
    assert grunwald_report(d, 1e-3, 100).max_magnitude_error_db > rep.max_magnitude_error_db   # memory matters
