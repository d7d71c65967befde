"""Discretisation at Ts as a cascade of sections: bounds for every realisation, DC gains, refusal.

Issue 13: ``control.sample_system`` on the 9th/11th-order polynomial of the Oustaloup realisations gave
a discrete FOC with a DC gain of ~0.25 (refined: thousands) instead of 0. The cascade discretisation
maps every zero and pole on its own, and the deployed map is Tustin with the frequency-warping
correction (`controller.fractional.warp_correction`). These tests check, for invfreqs, oustaloup,
refined-oustaloup and paper-eq66 at Ts = 1 and 2 ms, the bounds (0.5 dB, 3 deg) over the whole band
0.01 rad/s .. 0.8 x Nyquist, equal DC gains, a bounded gain from 0.8 x Nyquist up to Nyquist, and
that a missing or broken correction is refused, saying by how much.
"""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest
from scipy.signal import sosfilt

from controller.deployment import _h2_squared, realise_outer
from controller.design.outer import design_outer
from controller.errors import ControllerError, RealisationError
from controller.fractional.discretisation import (BOUND_DB, BOUND_DEG, NYQUIST_GAIN_LIMIT, DiscretisationErrors,
                                                  check_discretisation, discretisation_errors, discretise,
                                                  state_space_realisation, zpk_response)
from controller.fractional.warp_correction import _fit, corrected_zpk, fit_warp_correction
from controller.registry import make_law, outer_design

REALISATIONS = ["invfreqs", "oustaloup", "refined-oustaloup", "paper-eq66"]


@pytest.mark.parametrize("Ts", [1e-3, 2e-3])
@pytest.mark.parametrize("realisation", REALISATIONS)
def test_every_realisation_meets_the_bounds_to_0_8_nyquist_and_keeps_the_dc_gain(realisation: str,
                                                                                  Ts: float) -> None:
    d = outer_design("foc", math.pi / 8, realisation=realisation)
    r = realise_outer(d, Ts)                      # check=True: refused if it missed a bound
    e = r.errors
    assert r.discrete.method == "tustin-corrected" and e.correction_order >= 3
    # the bounds hold over the whole band 0.01 rad/s .. 0.8 x Nyquist (no narrower enforced band)
    assert e.band == pytest.approx((0.01, 0.8 * math.pi / Ts))
    assert e.checked_band == e.band
    assert e.max_magnitude_error_db <= BOUND_DB and e.max_phase_error_deg <= BOUND_DEG
    # C'(0) = 0 (offset rejection (39)): exactly 0 after discretisation too
    assert e.dc_gain_continuous == 0.0 and e.dc_gain_discrete == 0.0 and r.discrete.dc_gain == 0.0
    # above the band the discrete gain stays bounded, up to and at Nyquist
    assert 0.0 < e.nyquist_gain_ratio <= NYQUIST_GAIN_LIMIT
    assert 0.0 < e.nyquist_gain_discrete <= NYQUIST_GAIN_LIMIT * e.nyquist_gain_continuous
    assert abs(complex(r.discrete(-1.0))) == pytest.approx(e.nyquist_gain_discrete)
    # exactly the bilinear map of C R_hat (a numerically broken cascade misses this by dB)
    assert e.warping_residual_db < 1e-3
    assert np.all(np.abs(r.discrete.zpk[1]) < 1.0)
    # noise gain of the deployed controller, as deployment computes it
    d_ = r.discrete
    assert e.h2_norm_discrete == pytest.approx(math.sqrt(_h2_squared(d_.A, d_.B, d_.C, float(d_.D))), rel=1e-9)


@pytest.mark.parametrize("name", ["ioc57", "ioc58", "ioc59", "pd65"])
def test_integer_controllers_meet_the_bounds_too(name: str) -> None:
    d = outer_design(name, math.pi / 8)
    e = realise_outer(d, 2e-3).errors
    assert e.max_magnitude_error_db <= BOUND_DB and e.max_phase_error_deg <= BOUND_DEG
    assert e.nyquist_gain_ratio <= NYQUIST_GAIN_LIMIT
    if name == "pd65":                            # C'(0) = Kp != 0: kept exactly (R_hat(0) = 1)
        assert e.dc_gain_discrete == pytest.approx(e.dc_gain_continuous, rel=1e-12)
        assert e.dc_gain_continuous == pytest.approx(d.params["Kp"], rel=1e-12)


@pytest.mark.filterwarnings("ignore::scipy.linalg.LinAlgWarning")
def test_the_polynomial_route_was_broken_and_the_cascade_is_not() -> None:
    d = outer_design("foc", math.pi / 8, realisation="oustaloup")
    old = control.sample_system(d.c_prime, 2e-3, method="tustin", prewarp_frequency=20.0)
    old_dc = np.polyval(old.num[0][0], 1.0) / np.polyval(old.den[0][0], 1.0)
    assert abs(old_dc) > 0.1                      # the deployed FOC before issue 13: ~0.25
    assert realise_outer(d, 2e-3).discrete.dc_gain == 0.0


def test_uncorrected_tustin_is_refused_saying_by_how_much() -> None:
    d = outer_design("foc", math.pi / 8, realisation="invfreqs")
    # Tustin pre-warped at w_c, no correction: the warping costs ~7.7 dB at 0.8 x Nyquist
    with pytest.raises(RealisationError, match=r"magnitude error 7\.\d+ dB > 0.5 dB \(by 7\.\d+ dB\)"):
        realise_outer(d, 1e-3, warp_correction=False)
    e = realise_outer(d, 1e-3, warp_correction=False, check=False).errors
    x = 0.4 * math.pi
    assert e.max_magnitude_error_db > 0.9 * abs(20 * math.log10(x / math.tan(x)))
    # a zero-order hold lags a relative-degree-1 controller by w Ts / 2
    with pytest.raises(RealisationError, match=r"phase error .* deg > 3.0 deg \(by .* deg\)"):
        make_law("foc", method="zoh")


def test_a_broken_correction_is_refused() -> None:
    Ts = 2e-3
    d = outer_design("foc", math.pi / 8, realisation="oustaloup")
    zpk = d.realisable_zpk(Ts)
    corr = fit_warp_correction(zpk, Ts)
    scale = abs(complex(zpk_response(zpk, np.array([1j * d.w_c]))[0]))
    # a gain error of 1 dB in R_hat
    bad = dataclasses.replace(corr, gain=corr.gain * 10 ** (1.0 / 20))
    e = discretisation_errors(zpk, discretise(corrected_zpk(zpk, bad), Ts, "tustin"))
    with pytest.raises(RealisationError, match=r"magnitude error 1\.\d+ dB > 0.5 dB \(by 0\.\d+ dB\)"):
        check_discretisation(e, scale, "foc")
    # a correction that lost a pole makes C R_hat improper: refused before any sample is computed
    with pytest.raises(RealisationError, match="improper"):
        discretise(corrected_zpk(zpk, dataclasses.replace(corr, poles=corr.poles[:-1])), Ts, "tustin")
    # a correction whose slowest pole sits a decade too high: bounds missed near the top of the band
    i = int(np.argmin(np.abs(corr.poles)))
    moved = corr.poles.copy()
    moved[i] = moved[i] * 10.0
    if abs(moved[i].imag) > 0:                    # keep conjugate pairs
        j = int(np.argmin(np.abs(corr.poles - np.conj(corr.poles[i])) + (np.arange(len(moved)) == i) * 1e30))
        moved[j] = np.conj(moved[i])
    e = discretisation_errors(zpk, discretise(corrected_zpk(zpk, dataclasses.replace(corr, poles=moved)), Ts,
                                              "tustin"))
    with pytest.raises(RealisationError, match=r"misses the bounds on \[0.01, 1257\] rad/s: .*\(by "):
        check_discretisation(e, scale, "foc")
    # pd65 (C'(0) = Kp): a correction with R_hat(0) != 1 changes the DC gain, refused
    p = outer_design("pd65", math.pi / 8)
    pz = p.realisable_zpk(Ts)
    pc = fit_warp_correction(pz, Ts)
    e = discretisation_errors(pz, discretise(corrected_zpk(pz, dataclasses.replace(pc, gain=pc.gain * 1.01)),
                                             Ts, "tustin"))
    with pytest.raises(RealisationError, match=r"DC gain .* instead of .* \(off by"):
        check_discretisation(e, abs(p.params["Kp"]), "pd65")


def test_refusal_messages_say_by_how_much() -> None:
    err = DiscretisationErrors(band=(0.01, 1257.0), max_magnitude_error_db=0.1, max_phase_error_deg=0.1,
                               checked_band=(0.01, 1257.0), checked_magnitude_error_db=0.1,
                               checked_phase_error_deg=0.1, dc_gain_continuous=0.0, dc_gain_discrete=0.254,
                               warping_residual_db=0.0)
    with pytest.raises(RealisationError, match=r"DC gain 0.254 instead of 0 \(off by 0.254\)"):
        check_discretisation(err, 400.0, "foc")
    high = dataclasses.replace(err, dc_gain_discrete=0.0, nyquist_gain_ratio=3.0)
    with pytest.raises(RealisationError, match=r"3 x the continuous one > 2 x \(by 1.5 x\)"):
        check_discretisation(high, 400.0, "foc")
    check_discretisation(dataclasses.replace(high, nyquist_gain_ratio=1.5), 400.0, "foc")
    assert issubclass(RealisationError, ControllerError)


def test_the_correction_is_deterministic_cached_and_stable() -> None:
    zpk = outer_design("foc", math.pi / 8, realisation="paper-eq66").realisable_zpk(1e-3)
    a = fit_warp_correction(zpk, 1e-3)
    assert fit_warp_correction(zpk, 1e-3) is a                # cached per (controller, Ts)
    b = _fit(zpk, 1e-3)                                        # recomputed: same result, no random start
    np.testing.assert_allclose(np.sort_complex(b.poles), np.sort_complex(a.poles), rtol=1e-12)
    assert np.all(a.poles.real < 0) and a.max_error < 1.0
    assert float(np.real(zpk_response(a.zpk, np.array([0j]))[0])) == pytest.approx(1.0, abs=1e-12)


def test_state_space_cascade_reproduces_the_sections() -> None:
    d = outer_design("foc", math.pi / 8, realisation="refined-oustaloup")
    r = realise_outer(d, 2e-3)
    disc = r.discrete
    A, B, C, D = state_space_realisation(disc)
    assert A.shape == (disc.order, disc.order) and B.shape == (disc.order,) and D.shape == ()
    x = np.zeros(len(B))
    imp = np.zeros(2000)
    imp[0] = 1.0
    out = []
    for k in range(2000):
        out.append(C @ x + D * imp[k])
        x = A @ x + B * imp[k]
    ref = sosfilt(disc.sos, imp)
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-10 * np.max(np.abs(ref)))
    # the per-section response equals C R_hat mapped by plain Tustin, at the warped frequency
    w = np.array([1.0, 20.0, 100.0, 1000.0])
    hd = disc.frequency_response(w)
    hc = zpk_response(corrected_zpk(r.zpk, disc.correction), 1j * 2 / 2e-3 * np.tan(w * 2e-3 / 2))
    np.testing.assert_allclose(hd, hc, rtol=1e-8)


def test_zoh_and_matched_and_argument_errors() -> None:
    d = design_outer("ioc58")
    zoh = discretise(d.c_prime, 1e-3, "zoh")
    assert complex(zoh(np.exp(1j * 1e-3))) == pytest.approx(complex(d.c_prime(1j)), rel=0.01)
    matched = discretise(d.zpk, 1e-3, "matched")
    err = discretisation_errors(d.zpk, matched)
    assert err.dc_gain_discrete == 0.0 and err.method == "matched" and err.correction_order == 0
    with pytest.raises(RealisationError, match="improper"):
        discretise(design_outer("ioc57").c_prime, 1e-3)
    with pytest.raises(RealisationError, match="prewarp"):
        discretise(d.c_prime, 1e-3, "zoh", prewarp=20.0)
    with pytest.raises(RealisationError, match="prewarp"):
        discretise(d.c_prime, 1e-3, "tustin-corrected", prewarp=20.0)
    with pytest.raises(RealisationError, match="pi/Ts"):
        discretise(d.c_prime, 1e-3, "tustin", prewarp=5000.0)
    with pytest.raises(RealisationError, match="already discrete"):
        discretise(control.tf([1.0], [1.0, 0.5], 1e-3), 1e-3)


@pytest.mark.parametrize("db, deg, refused", [(0.49, 2.9, ""), (0.6, 1.0, r"magnitude error 0.6 dB > 0.5 dB \(by 0.1 dB\)"),
                                              (0.1, 3.2, r"phase error 3.2 deg > 3.0 deg \(by 0.2 deg\)")])
def test_the_bounds_are_exactly_issue_13s(db: float, deg: float, refused: str) -> None:
    """0.5 dB and 3 deg (issue 13), not a multiple: just inside passes, just outside is refused."""
    import dataclasses

    base = realise_outer(outer_design("foc", math.pi / 8), 2e-3).errors
    err = dataclasses.replace(base, max_magnitude_error_db=db, max_phase_error_deg=deg)
    if refused:
        with pytest.raises(RealisationError, match=refused):
            check_discretisation(err, 400.0, "foc")
    else:
        check_discretisation(err, 400.0, "foc")
