"""A keyword-friendly FMI 2.0 / 3.0 driver for the one-channel sensor and actuator FMUs' tests.

``unzipped, make_slave = sensor_fixtures("Encoder")`` in a test module gives it the module-scoped
extracted FMUs and a factory of instances that are all freed at teardown.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from fmpy import extract
from fmu_harness import Slave

import fmus


class Sensor:
    """A :class:`fmu_harness.Slave` with keyword set, its own clock and reset + re-initialize.

    Parameters
    ----------
    fmu
        Path of the ``.fmu``.
    unzip_dir
        The folder it was extracted to (shared by the instances of a test module).
    """

    def __init__(self, fmu: Path, unzip_dir: Path) -> None:
        self.slave = Slave(fmu, unzip_dir=unzip_dir, logging_on=True)
        self.slave.instantiate()
        self.params: dict[str, object] = {}
        self.time = 0.0

    @property
    def log(self) -> str:
        """Everything the FMU logged, one message per line."""
        return self.slave.log_text()

    def set(self, **values: object) -> None:
        for name, value in values.items():
            self.slave.set(name, value)

    def get(self, name: str) -> float | int | bool | str:
        value = self.slave.get(name)
        return bool(value) if self.slave.by_name[name].type == "Boolean" else value

    def initialize(self, **params: object) -> None:
        """Set parameters and inputs (remembered for :meth:`reset`) and initialize at t = 0."""
        self.params = dict(params)
        self.time = 0.0
        self.slave.initialize(0.0, self.params)

    def step(self, h: float) -> None:
        self.slave.step(self.time, h)
        self.time += h

    def reset(self) -> None:
        """Reset and re-initialize with the same parameters."""
        self.slave.reset()
        self.initialize(**self.params)


def sensor_fixtures(model: str) -> tuple[Callable, Callable]:
    """The ``unzipped`` and ``make_slave`` fixtures of one model, for a test module to bind.

    ``unzipped`` (module scope) extracts the model's FMI 2.0 and 3.0 FMUs once (built on demand by
    ``fmus.path``); ``make_slave(fmi=2)`` returns initialization-ready instances, freed at teardown.
    """

    @pytest.fixture(scope="module")
    def unzipped(tmp_path_factory: pytest.TempPathFactory) -> dict[int, tuple[Path, Path]]:
        out = {}
        for fmi in (2, 3):
            fmu = fmus.path(model, fmi=fmi)
            folder = tmp_path_factory.mktemp(f"{model}_fmi{fmi}")
            out[fmi] = (fmu, Path(extract(str(fmu), unzipdir=str(folder))))
        return out

    @pytest.fixture
    def make_slave(unzipped: dict[int, tuple[Path, Path]]) -> Iterator[Callable[..., Sensor]]:
        sensors: list[Sensor] = []

        def make(fmi: int = 2) -> Sensor:
            sensor = Sensor(*unzipped[fmi])
            sensors.append(sensor)
            return sensor

        yield make
        for sensor in sensors:
            sensor.slave.free()  # fmpy unloads the library in freeInstance

    return unzipped, make_slave
