"""Discrete building blocks of the laws: Tustin filters, state-space channels, inner-loop PID."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from controller.design.inner_loop import design_inner_loop
from controller.errors import ControllerError
from controller.laws.filters import InnerLoopPid, StateSpaceChannels, TustinFilter, tustin

TS = 0.002


def test_tustin_prewarp_matches_continuous_response_at_the_prewarp_frequency() -> None:
    num, den = [1.0, 1.0, 0.5, 0.0], [1.0, 1.0, 0.5, 0.125]  # H_hp of paper 1 Sec. VI-F
    w_p = 300.0
    bz, az = tustin(num, den, TS, prewarp=w_p)
    _, hz = signal.freqz(bz, az, worN=[w_p * TS])
    hc = np.polyval(num, 1j * w_p) / np.polyval(den, 1j * w_p)
    assert hz[0] == pytest.approx(hc, rel=1e-9)


def test_tustin_filter_step_matches_lfilter_and_primes_to_steady_state() -> None:
    f = TustinFilter([1.0], [1e-4, 2e-2, 1.0], TS)  # 1/(1 + 0.01 s)^2
    x = np.sin(np.linspace(0.0, 20.0, 400))
    f.prime(0.0)
    y = np.array([f.step(float(v)) for v in x])
    assert np.allclose(y, signal.lfilter(f.b, f.a, x), atol=1e-12)
    g = TustinFilter([1.0], [1e-4, 2e-2, 1.0], TS)
    assert [g.step(0.7) for _ in range(5)] == pytest.approx([0.7] * 5, abs=1e-12)  # no start-up transient


def test_improper_filter_is_refused() -> None:
    with pytest.raises(ControllerError, match="improper"):
        TustinFilter([1.0, 0.0], [1.0], TS)


def test_state_space_channels_match_dlsim() -> None:
    bz, az = tustin([2.0, 1.0], [0.02, 1.0, 5.0], TS)  # (2 s + 1)/(0.02 s^2 + s + 5)
    A, B, C, D = signal.tf2ss(bz, az)
    ss = StateSpaceChannels(A, B, C, D, channels=2)
    e = np.zeros(2)
    y = np.zeros(2)
    u = np.random.default_rng(1).normal(size=(200, 2))
    out = np.empty_like(u)
    for k in range(200):
        e[:] = u[k]
        ss.step(e, y)
        out[k] = y
    for ch in range(2):
        _, ref, _ = signal.dlsim((A, B, C, D, TS), u[:, ch])
        assert np.allclose(out[:, ch], ref[:, 0], atol=1e-10)


def simulate_motor(pid: InnerLoopPid, J: float, v: float, gain: float, ref: np.ndarray, sub: int = 20):
    """Motor theta'' = (gain q - v theta')/J under the sampled PID (zero-order hold), RK4 substeps."""
    x = np.zeros(2)
    th = np.empty(ref.size)
    qs = np.empty(ref.size)
    h = TS / sub
    for k, r in enumerate(ref):
        q = pid.step(float(r), float(x[0]), 0.0)
        qs[k] = q
        th[k] = x[0]
        f = lambda s: np.array([s[1], (gain * q - v * s[1]) / J])  # noqa: E731
        for _ in range(sub):
            k1 = f(x); k2 = f(x + h / 2 * k1); k3 = f(x + h / 2 * k2); k4 = f(x + h * k3)  # noqa: E702
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return th, qs


def test_inner_loop_tracks_like_m_of_s() -> None:
    J, v, gain = 6.2e-3, 30.4e-3, 0.3
    d = design_inner_loop(J, v, gain)
    pid = InnerLoopPid(d, TS, V_s=1e6)
    n = 300
    ref = np.full(n, 0.01)
    th, _ = simulate_motor(pid, J, v, gain, ref)
    t = np.arange(n) * TS
    eps = d.eps
    m_step = 0.01 * (1.0 - np.exp(-t / eps) * (1.0 + t / eps))  # step response of 1/(1+eps s)^2
    # sampled, Tustin-discretised PID with a zero-order hold: close to the continuous design
    assert np.max(np.abs(th - m_step)) < 0.08 * 0.01
    assert th[-1] == pytest.approx(0.01, rel=1e-3)


def test_inner_loop_saturation_and_anti_windup() -> None:
    J, v, gain = 6.2e-3, 30.4e-3, 0.3
    d = design_inner_loop(J, v, gain)
    pid = InnerLoopPid(d, TS, V_s=1.0)
    n = 1500
    ref = np.full(n, 0.5)
    th, q = simulate_motor(pid, J, v, gain, ref)
    assert np.max(np.abs(q)) <= 1.0
    assert np.mean(np.abs(q) >= 1.0) > 0.02  # it did saturate
    # conditional integration keeps the overshoot small and the loop settles at the reference
    assert np.max(th) < 0.5 * 1.05
    assert th[-1] == pytest.approx(0.5, rel=1e-3)


def test_inner_loop_coupling_torque_compensation() -> None:
    d = design_inner_loop(6.2e-3, 30.4e-3, 0.3)
    pid = InnerLoopPid(d, TS, V_s=10.0)
    # at rest on the reference the command is exactly the compensation Gamma/gain
    assert pid.step(0.2, 0.2, 0.09) == pytest.approx(0.09 / 0.3)
    assert pid.step(0.2, 0.2, 0.09) == pytest.approx(0.09 / 0.3)
    assert not math.isnan(pid.q_unsat)
