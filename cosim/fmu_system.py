"""A system made of one FMU file, for ``flexlink run MODEL.fmu`` (no TOML needed).

The instance is called after the model (``modelName`` made a valid instance name); every output
is recorded; the communication step, start and stop time come from the FMU's DefaultExperiment
(stop 1 s and 500 steps when it declares none), each overridable.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Any

from cosim.fmu_file import FmuFile
from cosim.system import System

logger = logging.getLogger(__name__)

DEFAULT_STOP_TIME = 1.0
DEFAULT_STEPS = 500


def single_fmu_system(
    path: str | Path,
    step_size: float | None = None,
    stop_time: float | None = None,
    start: dict[str, Any] | None = None,
    **options: Any,
) -> System:
    """The one-instance system of ``path``.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.fmu`` file.
    step_size, stop_time : float, optional
        Override the DefaultExperiment.
    start : dict, optional
        Start values of the instance.
    **options
        `cosim.system.Component` options (``interface``, ``solver``, ``rtol`` ...).
    """
    fmu = FmuFile.open(path)
    md = fmu.model_description
    exp = md.defaultExperiment
    t0 = float(exp.startTime) if exp is not None and exp.startTime is not None else 0.0
    t1 = float(stop_time) if stop_time is not None else (
        float(exp.stopTime) if exp is not None and exp.stopTime is not None else t0 + DEFAULT_STOP_TIME)
    if step_size is None:
        declared = exp.stepSize if exp is not None else None
        step_size = float(declared) if declared else (t1 - t0) / DEFAULT_STEPS
    name = re.sub(r"[^A-Za-z0-9_]", "_", md.modelName or Path(path).stem) or "model"
    system = System(f"{name}", step_size=float(step_size), stop_time=t1, start_time=t0,
                    base_dir=Path(path).resolve().parent)
    system.add_fmu(name, Path(path).resolve(), start=start, **options)
    outputs = [v.name for v in fmu.variables.values() if v.causality == "output"
               and v.type not in ("String", "Binary", "Clock")]
    system.record(*[f"{name}.{o}" for o in outputs])
    return system


__all__ = ["single_fmu_system"]
