"""Encoder FMU: floor quantisation to the link-side resolution, offset, 32-bit counter wrap,
parameter and input validation (through fmpy, FMI 2.0 and 3.0)."""

from __future__ import annotations


import numpy as np
import pytest
from fmu_harness import FMICallException
from sensor_slave import sensor_fixtures


MODEL = "Encoder"


unzipped, make_slave = sensor_fixtures(MODEL)

TWO_PI = 2 * np.pi


@pytest.mark.parametrize("fmi", [2, 3])
def test_floor_quantisation_to_link_side_resolution(make_slave, fmi: int) -> None:
    """counts = floor((theta + offset) / r), r = 2 pi / (counts_per_rev gear_ratio); theta_meas = counts r."""
    cpr, gear, offset = 2000, 100.0, 0.0123
    r = TWO_PI / (cpr * gear)
    slave = make_slave(fmi)
    slave.initialize(counts_per_rev=cpr, gear_ratio=gear, offset=offset)
    for theta in np.random.default_rng(7).uniform(-4.0, 4.0, 400):
        slave.set(theta=float(theta))
        counts = int(np.floor((theta + offset) / r))
        assert slave.get("counts") == counts
        meas = slave.get("theta_meas")
        assert meas == pytest.approx(counts * r, rel=1e-15, abs=1e-18)
        assert meas <= theta + offset + 1e-15 < meas + r  # a counter reading lags the edge
    # and through doStep, the input held over the step
    slave.set(theta=0.5)
    slave.step(0.002)
    assert slave.get("counts") == int(np.floor((0.5 + offset) / r))


def test_exact_multiples_and_negative_angles(make_slave) -> None:
    cpr, gear = 4096, 50.0
    r = TWO_PI / (cpr * gear)
    slave = make_slave(2)
    slave.initialize(counts_per_rev=cpr, gear_ratio=gear)
    for k in (-1000, -3, -1, 0, 1, 7, 123456):
        slave.set(theta=k * r)
        assert slave.get("counts") == k
    slave.set(theta=-0.1 * r)
    assert slave.get("counts") == -1 and slave.get("theta_meas") == pytest.approx(-r)
    slave.set(theta=0.999 * r)
    assert slave.get("counts") == 0 and slave.get("theta_meas") == 0.0


def test_ideal_encoder(make_slave) -> None:
    slave = make_slave(3)
    slave.initialize(counts_per_rev=0, offset=-0.25, theta=1.0)
    assert slave.get("theta_meas") == 0.75 and slave.get("counts") == 0
    slave.set(theta=0.123456789)
    assert slave.get("theta_meas") == pytest.approx(0.123456789 - 0.25, rel=1e-15)


def test_counter_wraps_like_32_bit_hardware(make_slave) -> None:
    cpr, gear = 2**24, 100.0
    r = TWO_PI / (cpr * gear)
    slave = make_slave(2)
    slave.initialize(counts_per_rev=cpr, gear_ratio=gear)
    k = 2**31 + 5
    slave.set(theta=(k + 0.5) * r)
    assert slave.get("counts") == k - 2**32
    assert slave.get("theta_meas") == pytest.approx(k * r, rel=1e-15)


@pytest.mark.parametrize(
    ("name", "value"),
    [("gear_ratio", 0.0), ("gear_ratio", -100.0), ("gear_ratio", float("nan")), ("counts_per_rev", -1),
     ("offset", float("inf"))],
)
@pytest.mark.parametrize("fmi", [2, 3])
def test_invalid_parameter_is_refused_naming_it(make_slave, fmi: int, name: str, value: float) -> None:
    slave = make_slave(fmi)
    with pytest.raises(FMICallException):
        slave.initialize(**{name: value})
    assert name in slave.log


def test_non_finite_and_huge_inputs(make_slave) -> None:
    slave = make_slave(2)
    slave.initialize(counts_per_rev=1000)
    with pytest.raises(FMICallException):
        slave.set(theta=float("inf"))
    assert "theta" in slave.log
    other = make_slave(3)
    other.initialize(counts_per_rev=1000)
    other.set(theta=1e300)
    with pytest.raises(FMICallException):
        other.step(0.002)
    assert "theta" in other.log and "9e15" in other.log
