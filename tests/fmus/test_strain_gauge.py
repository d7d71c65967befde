"""StrainGauge FMU: paper 1 Fig. 9 disturbance shape, eq. (25) units, noise statistics and
reproducibility, CSV playback, low-pass and ADC, parameter validation (through fmpy, FMI 2.0 and 3.0)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from fmu_harness import FMICallException
from sensor_slave import Sensor, sensor_fixtures


MODEL = "StrainGauge"


unzipped, make_slave = sensor_fixtures(MODEL)


def record(slave: Sensor, n_steps: int, h: float, names: tuple[str, ...],
           inputs: Callable[[float], dict[str, float]] | None = None) -> dict[str, np.ndarray]:
    """Outputs at t = start and after each of ``n_steps`` steps; inputs set before each step."""
    rows = {name: [] for name in ("time", *names)}

    def sample() -> None:
        rows["time"].append(slave.time)
        for name in names:
            rows[name].append(slave.get(name))

    sample()
    for _ in range(n_steps):
        if inputs is not None:
            slave.set(**inputs(slave.time))
        slave.step(h)
        sample()
    return {name: np.asarray(values) for name, values in rows.items()}


FIG9 = dict(channel=1, disturbance_unit=1, kappa=0.5686, offset=0.0034, offset_time=0.0,
            ramp_enabled=True, ramp_start=4.0, ramp_duration=6.0, ramp_end=0.045)


def fig9_reference(t: np.ndarray, p: dict) -> np.ndarray:
    """Paper 1 Fig. 9 as a piecewise-linear function through its corner points (from the parameters)."""
    corners_t = [p["offset_time"], p["ramp_start"], p["ramp_start"] + p["ramp_duration"]]
    corners_v = [p["offset"], p["offset"], p["ramp_end"]]
    return np.where(t >= p["offset_time"], np.interp(t, corners_t, corners_v), 0.0)


# ---- paper 1 Fig. 9 and eq. (25) -------------------------------------------------------------


@pytest.mark.parametrize("fmi", [2, 3])
def test_fig9_disturbance_shape_and_tip_angle_conversion(make_slave, fmi: int) -> None:
    """Offset 0.0034 from 0 s, linear 4 s -> 10 s up to 0.045, held to 14 s and beyond (paper 1 Fig. 9);
    gamma = -d kappa cos(theta2) on the azimuth channel with theta2 != 0 (eq. (25))."""
    slave = make_slave(fmi)
    theta2 = np.pi / 8
    slave.initialize(**FIG9, theta2=theta2, Gamma_true=0.0)
    h = 0.002
    gamma_true = lambda t: 0.1 * np.sin(3.0 * t)  # noqa: E731 -- any true torque
    out = record(slave, 8000, h, ("d_tip", "gamma", "Gamma_meas"),
                 inputs=lambda t: {"Gamma_true": gamma_true(t)})
    t = out["time"]
    assert t[-1] == pytest.approx(16.0)
    expected = fig9_reference(t, FIG9)
    np.testing.assert_allclose(out["d_tip"], expected, rtol=0, atol=1e-12)
    # corner values themselves, from the parameters
    assert out["d_tip"][0] == pytest.approx(FIG9["offset"], abs=1e-15)
    k10 = int(round(10.0 / h))
    assert out["d_tip"][k10] == pytest.approx(FIG9["ramp_end"], abs=1e-12)
    assert np.all(out["d_tip"][k10:] == out["d_tip"][-1])  # held
    # eq. (25) solved for gamma, and d = -gamma / (kappa cos theta2)
    np.testing.assert_allclose(out["gamma"], -expected * FIG9["kappa"] * np.cos(theta2), rtol=0, atol=1e-13)
    np.testing.assert_allclose(-out["gamma"] / (FIG9["kappa"] * np.cos(theta2)), out["d_tip"], rtol=1e-12)
    # the true torque is held over each step and sampled at its start: Gamma_meas(t_k) = G(t_{k-1}) + gamma(t_k)
    np.testing.assert_allclose(out["Gamma_meas"][1:], gamma_true(t[:-1]) + out["gamma"][1:], rtol=0, atol=1e-14)


def test_fig9_variable_step_size_same_shape(make_slave) -> None:
    """The shape is evaluated at the end of each step whatever the step size."""
    slave = make_slave(2)
    slave.initialize(**FIG9)
    steps = np.random.default_rng(3).uniform(0.001, 0.2, size=150)
    times, values = [0.0], [slave.get("d_tip")]
    for h in steps:
        slave.step(float(h))
        times.append(slave.time)
        values.append(slave.get("d_tip"))
    np.testing.assert_allclose(values, fig9_reference(np.asarray(times), FIG9), rtol=0, atol=1e-12)


@pytest.mark.parametrize("channel", [1, 2])
def test_torque_unit_converts_to_tip_angle(make_slave, channel: int) -> None:
    """disturbance_unit = 0: gamma is the value itself, d_tip follows eq. (25) on each channel."""
    slave = make_slave(3)
    kappa, theta2, offset = 0.7, -0.6, 0.0123
    slave.initialize(channel=channel, disturbance_unit=0, kappa=kappa, offset=offset, theta2=theta2,
                     Gamma_true=0.25)
    assert slave.get("gamma") == offset
    expected_tip = -offset / (kappa * np.cos(theta2)) if channel == 1 else -offset / kappa
    assert slave.get("d_tip") == pytest.approx(expected_tip, rel=1e-14)
    assert slave.get("Gamma_meas") == pytest.approx(0.25 + offset, rel=1e-15)
    # theta2 is a direct-feedthrough input: a new value changes d_tip without a step
    slave.set(theta2=0.3)
    expected_tip = -offset / (kappa * np.cos(0.3)) if channel == 1 else -offset / kappa
    assert slave.get("d_tip") == pytest.approx(expected_tip, rel=1e-14)


def test_offset_step_time_and_ramp_as_step(make_slave) -> None:
    """The offset switches on at offset_time; ramp_duration = 0 is a step to ramp_end at ramp_start."""
    slave = make_slave(2)
    p = dict(disturbance_unit=0, offset=0.01, offset_time=0.5, ramp_enabled=True, ramp_start=1.0,
             ramp_duration=0.0, ramp_end=0.03)
    slave.initialize(**p)
    out = record(slave, 24, 0.0625, ("gamma",))
    t = out["time"]
    expected = np.where(t >= 0.5, 0.01, 0.0) + np.where(t >= 1.0, 0.03 - 0.01, 0.0)
    np.testing.assert_array_equal(out["gamma"], expected)


def test_channel1_torque_unit_refuses_vertical_configuration(make_slave) -> None:
    slave = make_slave(2)
    slave.initialize(channel=1, disturbance_unit=0, offset=0.01, theta2=0.2)
    slave.set(theta2=np.pi / 2 - 0.05)
    with pytest.raises(FMICallException):
        slave.step(0.002)
    assert "theta2" in slave.log and "vertical" in slave.log


# ---- noise -------------------------------------------------------------------------------------


def noise_run(slave: Sensor, n: int, h: float, **params: object) -> np.ndarray:
    slave.initialize(disturbance_unit=0, **params)
    return record(slave, n, h, ("gamma",))["gamma"]


def test_white_noise_mean_sigma_and_whiteness(make_slave) -> None:
    sigma, n = 0.02, 40000
    x = noise_run(make_slave(2), n - 1, 0.002, noise_type=1, noise_sigma=sigma, seed=11)
    se_mean = sigma / np.sqrt(n)
    se_std = sigma / np.sqrt(2 * n)
    assert abs(x.mean()) < 4 * se_mean
    assert abs(x.std(ddof=1) - sigma) < 4 * se_std
    lag1 = np.corrcoef(x[:-1], x[1:])[0, 1]
    assert abs(lag1) < 4 / np.sqrt(n)
    # Gaussian: fraction beyond 2 sigma (0.0455) within 4 binomial standard errors
    p = 0.0455002638963584
    assert abs(np.mean(np.abs(x) > 2 * sigma) - p) < 4 * np.sqrt(p * (1 - p) / n)


def test_band_limited_noise_statistics(make_slave) -> None:
    """Stationary from the first sample: mean 0 and std sigma within sampling error of an AR(1) sequence."""
    sigma, fc, h, n = 0.01, 5.0, 0.002, 60000
    x = noise_run(make_slave(3), n - 1, h, noise_type=2, noise_sigma=sigma, noise_cutoff=fc, seed=5)
    a = np.exp(-2 * np.pi * fc * h)
    se_mean = sigma / np.sqrt(n) * np.sqrt((1 + a) / (1 - a))
    se_var = sigma**2 * np.sqrt(2.0 / n * (1 + a**2) / (1 - a**2))
    assert abs(x.mean()) < 4 * se_mean
    assert abs(x.var() - sigma**2) < 4 * se_var
    lag1 = np.corrcoef(x[:-1], x[1:])[0, 1]
    assert lag1 == pytest.approx(a, abs=4 * np.sqrt((1 - a**2) / n))


def test_band_limited_noise_starts_stationary(make_slave) -> None:
    """Across many seeds, the first sample already has std sigma (no start-up transient)."""
    sigma, m = 0.01, 800
    slave = make_slave(2)
    firsts, tenths = [], []
    for seed in range(m):
        slave.initialize(disturbance_unit=0, noise_type=2, noise_sigma=sigma, noise_cutoff=2.0, seed=seed)
        firsts.append(slave.get("gamma"))
        for _ in range(10):
            slave.step(0.002)
        tenths.append(slave.get("gamma"))
        slave.slave.reset()
    for values in (firsts, tenths):
        assert abs(np.std(values) - sigma) < 4 * sigma / np.sqrt(2 * m)


def test_band_limited_noise_spectrum_rolls_off_at_cutoff(make_slave) -> None:
    """Welch PSD: band-averaged ratios at f_c and 8 f_c to the low-frequency level match the exact
    discrete first-order spectrum (half power at the cut-off)."""
    from scipy.signal import welch

    sigma, fc, h, n = 1.0, 10.0, 0.001, 2**17
    x = noise_run(make_slave(2), n - 1, h, noise_type=2, noise_sigma=sigma, noise_cutoff=fc, seed=2024)
    f, pxx = welch(x, fs=1 / h, nperseg=4096)
    a = np.exp(-2 * np.pi * fc * h)
    theory = 2 * h * sigma**2 * (1 - a**2) / (1 - 2 * a * np.cos(2 * np.pi * f * h) + a**2)

    def band(lo: float, hi: float, values: np.ndarray) -> float:
        sel = (f >= lo) & (f <= hi)
        return float(values[sel].mean())

    low = (0.5, 0.2 * fc)
    for lo, hi in ((0.85 * fc, 1.15 * fc), (7.0 * fc, 9.0 * fc)):
        measured = band(lo, hi, pxx) / band(*low, pxx)
        expected = band(lo, hi, theory) / band(*low, theory)
        assert measured == pytest.approx(expected, rel=0.15)
    # the -3 dB point: half the DC level (fc << 1/h)
    assert theory[np.argmin(abs(f - fc))] / theory[0] == pytest.approx(0.5, abs=0.02)
    assert band(*low, pxx) == pytest.approx(band(*low, theory), rel=0.15)


@pytest.mark.parametrize("noise_type", [1, 2])
def test_noise_reproducible_bit_for_bit(make_slave, noise_type: int) -> None:
    """Same seed and step size: identical bits across instances, after reset and after set FMU state;
    a different seed gives a different sequence."""
    params = dict(noise_type=noise_type, noise_sigma=0.01, noise_cutoff=20.0, seed=-12345)
    n, h = 500, 0.002
    a = noise_run(make_slave(2), n, h, **params)
    other = make_slave(3)
    b = noise_run(other, n, h, **params)
    assert a.view(np.uint64).tolist() == b.view(np.uint64).tolist()  # FMI 2 and 3: same model source
    other.reset()
    c = record(other, n, h, ("gamma",))["gamma"]
    assert c.view(np.uint64).tolist() == a.view(np.uint64).tolist()
    # get/set FMU state in the middle of the run
    other.reset()
    record(other, 200, h, ("gamma",))
    state, saved_time = other.slave.get_state(), other.time
    first = record(other, 100, h, ("gamma",))["gamma"]
    other.slave.set_state(state)
    other.time = saved_time
    again = record(other, 100, h, ("gamma",))["gamma"]
    other.slave.free_state(state)
    assert again.view(np.uint64).tolist() == first.view(np.uint64).tolist()
    d = noise_run(make_slave(2), n, h, **{**params, "seed": -12344})
    assert np.count_nonzero(d == a) == 0


# ---- playback ----------------------------------------------------------------------------------


def write_csv(path: Path, times, values, header: str = "time,value") -> Path:
    lines = [header, *(f"{t!r},{v!r}" for t, v in zip(times, values))]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("loop", [False, True])
def test_playback_interpolates_holds_and_loops(make_slave, tmp_path: Path, loop: bool) -> None:
    times = [0.5, 1.0, 2.5, 4.0]
    values = [0.0, 0.01, -0.005, 0.02]
    csv = write_csv(tmp_path / "dist.csv", times, values)
    scale = 1.5
    slave = make_slave(3)
    slave.initialize(disturbance_unit=0, offset=0.001, playback_file=str(csv), playback_scale=scale,
                     playback_loop=loop)
    h = 1.0 / 16  # exact in binary: sample times hit the recording's corners exactly
    out = record(slave, 160, h, ("gamma",))
    t = out["time"]
    if loop:
        period = times[-1] - times[0]
        t_rec = np.where(t >= times[-1], times[0] + np.mod(t - times[0], period), t)
    else:
        t_rec = t
    expected = 0.001 + scale * np.interp(t_rec, times, values)
    np.testing.assert_allclose(out["gamma"], expected, rtol=0, atol=1e-15)


def test_playback_relative_path_is_relative_to_cwd(make_slave, tmp_path: Path, monkeypatch) -> None:
    write_csv(tmp_path / "rec.csv", [0.0, 1.0], [0.0, 2.0])
    monkeypatch.chdir(tmp_path)
    slave = make_slave(2)
    slave.initialize(disturbance_unit=1, channel=2, kappa=0.5, playback_file="rec.csv")
    slave.step(0.25)
    assert slave.get("d_tip") == pytest.approx(0.5)
    assert slave.get("gamma") == pytest.approx(-0.5 * 0.5)
    slave.reset()  # reloads the file
    assert slave.get("d_tip") == 0.0


@pytest.mark.parametrize(
    ("content", "line", "what"),
    [
        ("time,value\n0.0,1.0\n0.1;2.0\n", 3, "cannot read"),
        ("t,v\n0.0,1.0\n", 1, "bad header"),
        ("time,value\n0.0,1.0\n0.2,1.0\n0.2,3.0\n", 4, "not greater"),
        ("time,value\n0.0,1.0\n0.1,nan\n", 3, "cannot read"),
        ("time,value\n0.0,1.0,7\n", 2, "cannot read"),
        ("time,value\n\n", 3, "no samples"),
    ],
)
def test_playback_malformed_csv_names_file_and_line(make_slave, tmp_path: Path, content: str, line: int,
                                                   what: str) -> None:
    csv = tmp_path / "bad.csv"
    csv.write_text(content)
    slave = make_slave(2)
    with pytest.raises(FMICallException):
        slave.initialize(playback_file=str(csv))
    assert str(csv) in slave.log
    assert f"line {line}" in slave.log
    assert what in slave.log
    assert "time,value" in slave.log  # the expected format


@pytest.mark.parametrize(("name", "what"), [("nope.csv", "cannot open"), ("", "read error"),
                                           ("nul.csv", "NUL byte")])
def test_playback_missing_or_unreadable_file(make_slave, tmp_path: Path, name: str, what: str) -> None:
    (tmp_path / "nul.csv").write_bytes(b"time,value\n0,1\x00\n")
    target = tmp_path / name  # "" -> the directory itself
    slave = make_slave(3)
    with pytest.raises(FMICallException):
        slave.initialize(playback_file=str(target))
    assert str(target) in slave.log and what in slave.log


# ---- measurement chain -------------------------------------------------------------------------


def test_lowpass_step_response_is_exact(make_slave) -> None:
    fc, h = 5.0, 0.002
    slave = make_slave(2)
    slave.initialize(lowpass_cutoff=fc, Gamma_true=0.25, offset=0.25)
    assert slave.get("Gamma_meas") == 0.5  # starts in equilibrium
    slave.set(Gamma_true=0.75)
    assert slave.get("Gamma_meas") == 0.5  # the filter state: no direct feedthrough
    out = record(slave, 300, h, ("Gamma_meas",), inputs=lambda t: {"Gamma_true": 0.75})
    T = 1 / (2 * np.pi * fc)
    np.testing.assert_allclose(out["Gamma_meas"], 1 - 0.5 * np.exp(-out["time"] / T), rtol=0, atol=1e-14)


def test_lowpass_attenuates_a_sine_at_cutoff_by_3db(make_slave) -> None:
    fc, h = 2.0, 0.0005
    slave = make_slave(3)
    slave.initialize(lowpass_cutoff=fc)
    n = int(4.0 / h)
    out = record(slave, n, h, ("Gamma_meas",), inputs=lambda t: {"Gamma_true": np.sin(2 * np.pi * fc * t)})
    tail = out["Gamma_meas"][n // 2:]
    assert tail.max() == pytest.approx(1 / np.sqrt(2), rel=0.01)


def test_adc_quantises_mid_tread_and_clips(make_slave) -> None:
    bits, full = 8, 0.8
    lsb = 2 * full / 2**bits
    slave = make_slave(2)
    slave.initialize(adc_bits=bits, adc_range=full, offset=0.0)
    rng = np.random.default_rng(1)
    values = np.concatenate([rng.uniform(-1.2, 1.2, 300), [0.0, 0.49 * lsb, -0.49 * lsb, 2.0, -2.0]])
    for x in values:
        slave.set(Gamma_true=float(x))
        k = np.clip(np.sign(x) * np.floor(abs(x) / lsb + 0.5), -(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
        assert slave.get("Gamma_meas") == pytest.approx(k * lsb, abs=1e-15)
    slave.set(Gamma_true=2.0)
    assert slave.get("Gamma_meas") == pytest.approx(full - lsb)
    slave.set(Gamma_true=-2.0)
    assert slave.get("Gamma_meas") == pytest.approx(-full)


def test_gamma_is_reported_before_lowpass_and_adc(make_slave) -> None:
    slave = make_slave(2)
    slave.initialize(adc_bits=4, adc_range=1.0, lowpass_cutoff=1.0, offset=0.0301)
    slave.step(0.01)
    assert slave.get("gamma") == 0.0301
    assert slave.get("Gamma_meas") == 0.0  # below half an LSB (0.0625)


# ---- invalid parameters ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "value"),
    [("kappa", 0.0), ("kappa", float("nan")), ("noise_sigma", -1.0), ("noise_cutoff", 0.0),
     ("adc_range", 0.0), ("ramp_duration", -1.0), ("noise_type", 3), ("channel", 0),
     ("disturbance_unit", 2), ("offset", float("inf")), ("adc_bits", 33)],
)
@pytest.mark.parametrize("fmi", [2, 3])
def test_invalid_parameter_is_refused_naming_it(make_slave, fmi: int, name: str, value: float) -> None:
    slave = make_slave(fmi)
    with pytest.raises(FMICallException):
        slave.initialize(**{name: value})
    assert name in slave.log


def test_non_finite_input_is_refused(make_slave) -> None:
    slave = make_slave(2)
    slave.initialize()
    with pytest.raises(FMICallException):
        slave.set(Gamma_true=float("nan"))
    assert "Gamma_true" in slave.log
