"""Encoder FMU: floor quantisation to the link-side resolution, offset, 32-bit counter wrap,
parameter and input validation (through fmpy, FMI 2.0 and 3.0)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from ctypes import byref
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import FMU3Slave
from fmpy import calloc, free
from fmpy.logging import addLoggerProxy

import fmus

MODEL = "Encoder"


# ---- a small fmpy driver (FMI 2.0 and 3.0 co-simulation) --------------------------------------


class Slave:
    """One FMU instance driven through fmpy's FMU2Slave / FMU3Slave, with its log captured.

    Parameters
    ----------
    unzip_dir
        Directory the ``.fmu`` was extracted to.
    md
        Its model description (``fmpy.read_model_description``).
    """

    def __init__(self, unzip_dir: str, md) -> None:
        self.md = md
        self.fmi = 3 if md.fmiVersion.startswith("3") else 2
        self.vars = {v.name: v for v in md.modelVariables}
        kwargs = dict(guid=md.guid, unzipDirectory=unzip_dir, instanceName="sensor",
                      modelIdentifier=md.coSimulation.modelIdentifier)
        self.messages: list[str] = []
        self.params: dict[str, object] = {}
        self.time = 0.0
        self.freed = False
        if self.fmi == 2:
            self.fmu = FMU2Slave(**kwargs)
            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: self._log(msg))
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            addLoggerProxy(byref(cb))
            self._callbacks = cb  # keep alive
            self.fmu.instantiate(callbacks=cb, loggingOn=True)
        else:
            self.fmu = FMU3Slave(**kwargs)
            self.fmu.instantiate(loggingOn=True, logMessage=lambda env, status, cat, msg: self._log(msg))

    def _log(self, message: bytes) -> None:
        self.messages.append(message.decode("utf-8", "replace"))

    @property
    def log(self) -> str:
        """Everything the FMU logged, one message per line."""
        return "\n".join(self.messages)

    def set(self, **values: object) -> None:
        """Set variables by name (the type is taken from the model description)."""
        for name, value in values.items():
            v = self.vars[name]
            vr = [v.valueReference]
            if v.type in ("Real", "Float64"):
                (self.fmu.setReal if self.fmi == 2 else self.fmu.setFloat64)(vr, [float(value)])
            elif v.type in ("Integer", "Int32"):
                (self.fmu.setInteger if self.fmi == 2 else self.fmu.setInt32)(vr, [int(value)])
            elif v.type == "Boolean":
                self.fmu.setBoolean(vr, [bool(value)])
            else:
                self.fmu.setString(vr, [str(value)])

    def get(self, name: str) -> float | int | bool | str:
        """Get one variable by name."""
        v = self.vars[name]
        vr = [v.valueReference]
        if v.type in ("Real", "Float64"):
            return (self.fmu.getReal if self.fmi == 2 else self.fmu.getFloat64)(vr)[0]
        if v.type in ("Integer", "Int32"):
            return (self.fmu.getInteger if self.fmi == 2 else self.fmu.getInt32)(vr)[0]
        if v.type == "Boolean":
            return bool(self.fmu.getBoolean(vr)[0])
        return self.fmu.getString(vr)[0]

    def initialize(self, start: float = 0.0, **params: object) -> None:
        """Set parameters and inputs (remembered for :meth:`reset`) and run initialization."""
        self.params = dict(params)
        self.time = start
        if self.fmi == 2:
            self.fmu.setupExperiment(startTime=start)
            self.set(**params)
            self.fmu.enterInitializationMode()
        else:
            self.set(**params)
            self.fmu.enterInitializationMode(startTime=start)
        self.fmu.exitInitializationMode()

    def step(self, h: float) -> None:
        """One communication step of size ``h``."""
        self.fmu.doStep(self.time, h)
        self.time += h

    def reset(self) -> None:
        """Reset and re-initialize with the same parameters."""
        self.fmu.reset()
        self.initialize(0.0, **self.params)

    def close(self) -> None:
        """Free the instance (also after an error)."""
        if not self.freed:
            self.freed = True
            self.fmu.freeInstance()


@pytest.fixture(scope="module")
def unzipped(tmp_path_factory: pytest.TempPathFactory) -> dict[int, tuple[str, object]]:
    """The model's FMI 2.0 and 3.0 FMUs (built on demand by ``fmus.path``), extracted once."""
    out = {}
    for fmi in (2, 3):
        path = fmus.path(MODEL, fmi=fmi)
        target = tmp_path_factory.mktemp(f"{MODEL}_fmi{fmi}")
        out[fmi] = (extract(str(path), unzipdir=str(target)), read_model_description(str(path)))
    return out


@pytest.fixture
def make_slave(unzipped: dict[int, tuple[str, object]]) -> Iterator[Callable[..., Slave]]:
    """Factory ``make_slave(fmi=2)`` of instances, all freed at teardown."""
    slaves: list[Slave] = []

    def make(fmi: int = 2) -> Slave:
        slave = Slave(*unzipped[fmi])
        slaves.append(slave)
        return slave

    yield make
    for slave in slaves:
        slave.close()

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
