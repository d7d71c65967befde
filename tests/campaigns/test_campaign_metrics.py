"""Every metric of campaigns.metrics on synthetic signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from campaigns import metrics as M

DT = 1e-3
T = np.arange(0.0, 10.0 + DT / 2, DT)


def test_steady_state_error_is_the_mean_over_the_final_window():
    e = np.where(T < 8.0, 1.0, 0.25)
    assert M.steady_state_error(T, e, 2.0) == pytest.approx(0.25, abs=1e-3)
    assert M.steady_state_error(T, -e, 1.0) == pytest.approx(-0.25)


def test_max_and_mean_abs_between():
    e = np.sin(2 * np.pi * T)                       # |e| peaks at 1, mean |e| = 2/pi
    assert M.max_abs_between(T, e, 2.0, 4.0) == pytest.approx(1.0, abs=1e-6)
    assert M.mean_abs_between(T, e, 2.0, 4.0) == pytest.approx(2 / np.pi, rel=1e-3)
    assert math.isnan(M.max_abs_between(T, e, 20.0, 30.0))


def test_iae_of_a_constant_and_a_sine():
    assert M.iae(T, np.full_like(T, -0.5)) == pytest.approx(5.0)
    assert M.iae(T, np.sin(2 * np.pi * T)) == pytest.approx(10 * 2 / np.pi, rel=1e-4)


def test_overshoot_of_a_second_order_step():
    zeta, wn = 0.3, 10.0
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * T) * (np.cos(wd * T) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * T))
    expected = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert M.overshoot_percent(T, y, 0.0, 1.0, 0.0) == pytest.approx(expected, rel=1e-3)
    # a move downwards: the overshoot is below the target
    assert M.overshoot_percent(T, -2 * y, 0.0, -2.0, 0.0) == pytest.approx(expected, rel=1e-3)
    assert M.overshoot_percent(T, np.minimum(T, 1.0), 0.0, 1.0, 0.0) == 0.0
    assert math.isnan(M.overshoot_percent(T, y, 1.0, 1.0, 0.0))


def test_settling_time_of_an_exponential():
    e = np.exp(-(T - 1.0) / 0.5) * (T >= 1.0)       # from t = 1 s: |e| < 0.02 after 0.5 ln 50
    assert M.settling_time(T, e, 0.02, 1.0) == pytest.approx(0.5 * math.log(50), abs=2 * DT)
    assert M.settling_time(T, np.zeros_like(T), 0.02, 1.0) == 0.0
    assert math.isnan(M.settling_time(T, np.ones_like(T), 0.02, 1.0))


def test_residual_vibration_ignores_a_drift():
    x = 0.3 + 0.01 * T + 0.002 * np.sin(2 * np.pi * 2.3 * T)
    # the straight-line fit also absorbs a little of the sine (4.6 periods in the window): ~2 %
    assert M.residual_vibration(T, x, 2.0) == pytest.approx(0.002, rel=3e-2)
    assert M.residual_vibration(T, 0.3 + 0.01 * T, 2.0) == pytest.approx(0.0, abs=1e-12)


def test_rms_and_high_frequency_content():
    low = 3.0 * np.sin(2 * np.pi * 1.0 * T)
    high = 0.5 * np.sin(2 * np.pi * 50.0 * T)
    assert M.rms(high) == pytest.approx(0.5 / math.sqrt(2), rel=1e-3)
    assert M.hf_rms(low + high + 7.0, DT, 20.0) == pytest.approx(0.5 / math.sqrt(2), rel=1e-3)
    assert M.hf_rms(low + 7.0, DT, 20.0) == pytest.approx(0.0, abs=1e-3)


def test_saturation_fraction_and_divergence():
    flags = (T < 2.5).astype(float)
    assert M.fraction_true(flags) == pytest.approx(2500 / T.size)
    assert not M.diverged([np.sin(T)])
    assert M.diverged([np.sin(T), np.r_[0.0, np.nan]])
    assert M.diverged([2.0 * np.sin(T)], limit=1.0)


def test_contact_delay_and_rebounds():
    contact = (T >= 1.2).astype(float)
    stage = np.where(T >= 1.25, 2.0, 1.0)
    assert M.contact_detection_delay(T, contact, stage) == pytest.approx(0.05, abs=DT / 2)
    assert math.isnan(M.contact_detection_delay(T, np.zeros_like(T), stage))
    count = np.cumsum(np.r_[0, np.diff((np.sin(3 * T) > 0.5).astype(int)) == 1])   # 5 contact starts
    assert M.rebounds(count) == count.max() - 1
    assert math.isnan(M.rebounds(np.zeros_like(T)))


def test_metrics_2dof_on_a_synthetic_run():
    ref = np.column_stack([np.full_like(T, 0.3), np.full_like(T, 0.4)])
    phi = ref.copy()
    phi[:, 0] -= 0.006                                 # constant azimuth error (PD-like offset)
    data = {"time": T, "plant.phi1": phi[:, 0], "plant.phi2": phi[:, 1],
            "port.q1": np.zeros_like(T), "port.q2": np.zeros_like(T),
            "amp1.saturated": (T < 1.0).astype(float), "amp2.saturated": np.zeros_like(T),
            "u_hat1": np.zeros_like(T), "u_hat2": np.zeros_like(T)}
    m = M.metrics_2dof(data, ref=ref, targets=((0.0, 0.0), (0.3, 0.4)), move=(0.0, 0.0), l=0.5,
                       ss_window=1.0, ramp=(4.0, 6.0), dt=DT)
    assert m["ss_error_phi1_rad"] == pytest.approx(0.006)
    assert m["ss_tip_error_rad"] == pytest.approx(0.006)
    # tip distance of an azimuth error: 2 l cos(phi2) sin(e/2)
    assert m["ss_tip_error_mm"] == pytest.approx(1000 * 2 * 0.5 * math.cos(0.4) * math.sin(0.003), rel=1e-9)
    assert m["iae"] == pytest.approx(0.06)
    assert m["ramp_error_rad"] == pytest.approx(0.006)
    assert m["saturation_fraction"] == pytest.approx(1000 / T.size)
    assert m["diverged"] is False


def test_metrics_1dof_on_a_synthetic_contact():
    contact = (T >= 1.0).astype(float)
    gamma = np.where(T >= 1.0, 0.1 * (1 - np.exp(-(T - 1.0) / 0.1)) + 0.002, 0.0)
    data = {"time": T, "plant.theta_l": np.zeros_like(T), "plant.in_contact": contact,
            "plant.Gamma_c": gamma, "plant.F_contact": gamma / 0.5, "plant.contact_count": np.maximum.accumulate(contact),
            "port.q": np.zeros_like(T), "amp.saturated": np.zeros_like(T),
            "stage": np.where(T >= 1.03, 3.0, 1.0)}
    m = M.metrics_1dof(data, ref=np.zeros_like(T), torque_ref=0.1, l=0.5, ss_window=1.0, ramp=None, dt=DT)
    assert m["ss_force_error_Nm"] == pytest.approx(0.002, abs=1e-9)
    assert m["contact_detection_delay_s"] == pytest.approx(0.03, abs=DT / 2)
    assert m["rebounds"] == 0.0
    assert m["contact_time_s"] == pytest.approx(1.0)


@pytest.mark.parametrize("zeta", [0.05, 0.15, 0.3, 0.5])
def test_damping_ratio_of_a_damped_oscillation(zeta):
    wn = 14.0
    wd = wn * math.sqrt(1 - zeta**2)
    t0 = 1.0
    e = np.where(T >= t0, 0.02 * np.exp(-zeta * wn * (T - t0)) * np.cos(wd * (T - t0)), 0.0)
    assert M.damping_ratio(T, e, t0) == pytest.approx(zeta, abs=0.01)
    # a small offset ripple below the floor changes nothing; pure noise-free decay into the floor stops the fit
    assert M.damping_ratio(T, e + 1e-7 * np.sin(500 * T), t0) == pytest.approx(zeta, abs=0.01)


def test_damping_ratio_sign_and_missing_oscillation():
    wn = 14.0
    growing = 1e-4 * np.exp(0.05 * wn * T) * np.cos(wn * T)
    assert M.damping_ratio(T, growing, 0.5) == pytest.approx(-0.05, abs=0.01)
    assert math.isnan(M.damping_ratio(T, np.exp(-T), 0.0))            # no oscillation
    assert math.isnan(M.damping_ratio(T, np.zeros_like(T), 0.0))      # nothing above the floor
    assert M.extrema(np.array([0.0, 1.0, 1.0, 0.0, -1.0, 0.0])).tolist() == [1, 4]


def test_vibration_growth_of_growing_stationary_and_decaying_vibrations():
    w = 2 * np.pi * 2.3
    # amplitude 1e-3 exp(a t): the ratio over the second half of [2, 10] s, windows 1 s apart
    # by (10 - 0.5) - 6 = 3.5 s, is about exp(3.5 a)
    for a in (0.2, 0.0, -0.2):
        x = 1e-3 * np.exp(a * T) * np.sin(w * T)
        assert M.vibration_growth(T, x, 2.0, 1.0) == pytest.approx(math.exp(3.5 * a), rel=0.1)
    assert math.isnan(M.vibration_growth(T, np.sin(w * T), 9.0, 1.0))   # windows overlap
    assert math.isnan(M.vibration_growth(T, np.where(T > 8, np.sin(w * T), 0.0), 2.0, 1.0))  # flat early window


def test_saturation_counts_commands_clipped_by_the_controller():
    flags = (T < 1.0).astype(float)
    q = np.where((T >= 2.0) & (T < 2.5), -1.2, 0.3)            # held at -V_s by the law for 0.5 s
    assert M.saturation_fraction([flags], [q], None) == pytest.approx(1000 / T.size)
    assert M.saturation_fraction([flags], [q], 1.2) == pytest.approx(1500 / T.size)
    assert M.saturation_fraction([np.zeros_like(T)], [q], 5.0) == 0.0
