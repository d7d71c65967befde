"""MotorAmplifier FMU: saturation, DAC quantisation, exact current-loop lag, torque n K_m q,
parameter and input validation (through fmpy, FMI 2.0 and 3.0)."""

from __future__ import annotations


import numpy as np
import pytest
from fmu_harness import FMICallException
from sensor_slave import sensor_fixtures


MODEL = "MotorAmplifier"


unzipped, make_slave = sensor_fixtures(MODEL)


def dac_reference(u: float, v_s: float, bits: int) -> float:
    """Independent oracle: clip to +-V_s, then a two's-complement mid-tread DAC over [-V_s, V_s]."""
    clipped = min(max(u, -v_s), v_s)
    if bits == 0:
        return clipped
    lsb = 2 * v_s / 2**bits
    k = np.sign(clipped) * np.floor(abs(clipped) / lsb + 0.5)
    return float(np.clip(k, -(2 ** (bits - 1)), 2 ** (bits - 1) - 1) * lsb)


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("bits", [0, 4, 12])
def test_saturation_dac_and_torque(make_slave, fmi: int, bits: int) -> None:
    """q = DAC(clip(u)), saturated = |u| > V_s, tau = n K_m q, all with direct feedthrough."""
    n, k_m, v_s = 100.0, 0.003, 10.0
    slave = make_slave(fmi)
    slave.initialize(n=n, K_m=k_m, V_s=v_s, dac_bits=bits)
    for u in np.concatenate([np.linspace(-25.0, 25.0, 201), [v_s, -v_s, 0.0]]):
        slave.set(u=float(u))
        q = dac_reference(float(u), v_s, bits)
        assert slave.get("q") == pytest.approx(q, abs=1e-12)
        assert slave.get("tau") == pytest.approx(n * k_m * q, abs=1e-12)
        assert slave.get("saturated") == (abs(u) > v_s)
    slave.set(u=1e9)
    assert slave.get("q") == pytest.approx(v_s - (2 * v_s / 2**bits if bits else 0.0))


def test_paper2_motor_constants(make_slave) -> None:
    """Paper 2 Table 2: K_m = 0.21 N.m/V, V_s = 1.2 V, n = 100 -> maximum torque n K_m V_s."""
    n, k_m, v_s = 100.0, 0.21, 1.2
    slave = make_slave(3)
    slave.initialize(n=n, K_m=k_m, V_s=v_s, u=-5.0)
    assert slave.get("tau") == pytest.approx(-n * k_m * v_s, rel=1e-15)
    assert slave.get("saturated") is True
    slave.step(0.001)
    assert slave.get("q") == -v_s


@pytest.mark.parametrize("fmi", [2, 3])
def test_current_lag_is_exact_first_order(make_slave, fmi: int) -> None:
    """With current_lag = T, a step in u gives q_k = u (1 - exp(-t_k / T)) exactly; q has no feedthrough."""
    lag, h, u = 0.01, 0.002, 4.0
    slave = make_slave(fmi)
    slave.initialize(current_lag=lag, u=0.0)
    slave.set(u=u)
    assert slave.get("q") == 0.0  # lag state: unchanged until the next step
    qs, times = [], []
    for _ in range(50):
        slave.step(h)
        qs.append(slave.get("q"))
        times.append(slave.time)
    expected = u * (1 - np.exp(-np.asarray(times) / lag))
    np.testing.assert_allclose(qs, expected, rtol=0, atol=1e-13)
    assert slave.get("tau") == pytest.approx(100 * 0.003 * qs[-1], rel=1e-15)


def test_current_lag_with_variable_steps_and_saturation(make_slave) -> None:
    """Exact for any step size; the lag follows the clipped command; `saturated` reacts at once."""
    lag, v_s = 0.05, 2.0
    slave = make_slave(2)
    slave.initialize(current_lag=lag, V_s=v_s, u=1.0)
    assert slave.get("q") == 1.0  # starts in equilibrium with the initial command
    slave.set(u=7.0)
    assert slave.get("saturated") is True
    q, t = 1.0, 0.0
    for h in (0.001, 0.013, 0.2, 0.0005, 0.05):
        slave.step(h)
        q = v_s + (q - v_s) * np.exp(-h / lag)
        t += h
        assert slave.get("q") == pytest.approx(q, rel=1e-14)


def test_reset_reruns_bit_identically(make_slave) -> None:
    slave = make_slave(2)
    slave.initialize(current_lag=0.003, dac_bits=10, u=0.3)
    inputs = np.random.default_rng(0).uniform(-12, 12, 200)

    def run() -> list[float]:
        out = []
        for u in inputs:
            slave.set(u=float(u))
            slave.step(0.002)
            out.append(slave.get("tau"))
        return out

    first = run()
    slave.reset()
    assert np.asarray(run()).view(np.uint64).tolist() == np.asarray(first).view(np.uint64).tolist()


@pytest.mark.parametrize(
    ("name", "value"),
    [("V_s", 0.0), ("V_s", -1.0), ("V_s", float("nan")), ("n", 0.0), ("K_m", float("inf")),
     ("current_lag", -0.1), ("dac_bits", -1), ("dac_bits", 33)],
)
@pytest.mark.parametrize("fmi", [2, 3])
def test_invalid_parameter_is_refused_naming_it(make_slave, fmi: int, name: str, value: float) -> None:
    slave = make_slave(fmi)
    with pytest.raises(FMICallException):
        slave.initialize(**{name: value})
    assert name in slave.log


@pytest.mark.parametrize("fmi", [2, 3])
def test_non_finite_input_is_refused_naming_u(make_slave, fmi: int) -> None:
    slave = make_slave(fmi)
    slave.initialize(u=1.0)
    with pytest.raises(FMICallException):
        slave.set(u=float("nan"))
        slave.step(0.002)
    assert "u" in slave.log and ("nan" in slave.log.lower() or "finite" in slave.log)
