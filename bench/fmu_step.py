"""Microseconds per communication step of every built FMU, next to the call floor.

One step = set all Float64 inputs + doStep + get all Float64 outputs, through fmpy's low-level
ctypes functions (``fmi2SetReal/fmi2DoStep/fmi2GetReal`` or the FMI 3 ``Float64`` ones) with
preallocated arrays, at the model's default step size. The floor is the trivial ``Passthrough``
FMU built the same way (same runtime, same calls, y = u); the ratio is measured in the same run.
Target for the plants: <= 2x the floor.

If ``bench/plant_accuracy.py`` exists (written by the plant work), its ``accuracy_figures(fmi)``
is printed too.

Run: ``python bench/fmu_step.py [--steps N] [--repeat R] [--model NAME ...] [--fmi 2|3|both]``
"""

from __future__ import annotations

import argparse
import ctypes
import importlib
import logging
import sys
import time
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent
if str(_ROOT) not in sys.path:  # a checkout without `pip install`
    sys.path.insert(0, str(_ROOT))

import fmus  # noqa: E402
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.fmi3 import FMU3Slave  # noqa: E402

logger = logging.getLogger(__name__)

FLOOR_MODEL = "Passthrough"


def _float_vars(md, causality: str) -> list:
    return [v for v in md.modelVariables if v.causality == causality and v.type in ("Real", "Float64")]


class StepTimer:
    """One instantiated FMU, ready to time runs of set inputs + doStep + get outputs."""

    def __init__(self, model: str, fmi: int) -> None:
        self.model, self.fmi = model, fmi
        unzip = extract(str(fmus.path(model, fmi=fmi)))
        md = read_model_description(unzip)
        inputs, outputs = _float_vars(md, "input"), _float_vars(md, "output")
        self.n_in, self.n_out = len(inputs), len(outputs)
        experiment = md.defaultExperiment
        self.h = float(experiment.stepSize) if experiment and experiment.stepSize else 1e-3
        cls = FMU3Slave if fmi == 3 else FMU2Slave
        self.slave = cls(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                         instanceName="bench")
        self.slave.instantiate()
        self.vr_in = (ctypes.c_uint32 * self.n_in)(*[v.valueReference for v in inputs])
        self.u = (ctypes.c_double * self.n_in)(*[float(v.start or 0.0) for v in inputs])
        self.vr_out = (ctypes.c_uint32 * self.n_out)(*[v.valueReference for v in outputs])
        self.y = (ctypes.c_double * self.n_out)()
        self.runs: list[float] = []

    def run(self, steps: int) -> float:
        """Time ``steps`` steps from t = 0 (after reset + initialization); us per step."""
        slave, fmi, h = self.slave, self.fmi, self.h
        slave.reset()
        if fmi == 3:
            slave.enterInitializationMode(startTime=0.0)
        else:
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
        slave.exitInitializationMode()
        f = slave._functions  # the raw ctypes functions (no Python wrapper per call)
        c, vr_in, u, vr_out, y, n_in, n_out = slave.component, self.vr_in, self.u, self.vr_out, self.y, self.n_in, self.n_out
        t = 0.0
        if fmi == 3:
            set_f, do_step, get_f = f["fmi3SetFloat64"], f["fmi3DoStep"], f["fmi3GetFloat64"]
            flags = [ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool()]
            last = ctypes.c_double()
            refs = (*[ctypes.byref(x) for x in flags], ctypes.byref(last))
            start = time.perf_counter()
            for _k in range(steps):
                set_f(c, vr_in, n_in, u, n_in)
                status = do_step(c, t, h, True, *refs)
                get_f(c, vr_out, n_out, y, n_out)
                if status > 1:
                    raise RuntimeError(f"{self.model} FMI 3: doStep failed at t = {t}")
                t += h
        else:
            set_f, do_step, get_f = f["fmi2SetReal"], f["fmi2DoStep"], f["fmi2GetReal"]
            start = time.perf_counter()
            for _k in range(steps):
                set_f(c, vr_in, n_in, u)
                status = do_step(c, t, h, 1)
                get_f(c, vr_out, n_out, y)
                if status > 1:
                    raise RuntimeError(f"{self.model} FMI 2: doStep failed at t = {t}")
                t += h
        us = (time.perf_counter() - start) / steps * 1e6
        self.runs.append(us)
        return us

    @property
    def best(self) -> float:
        """The fastest run: the least disturbed by other processes on a shared machine."""
        return min(self.runs)

    def close(self) -> None:
        self.slave.freeInstance()


def compare_with_floor(model: str, fmi: int, steps: int, repeat: int) -> tuple[StepTimer, StepTimer]:
    """Time ``model`` and the floor alternately (same machine load), ``repeat`` runs each."""
    floor, timer = StepTimer(FLOOR_MODEL, fmi), StepTimer(model, fmi)
    try:
        for _ in range(repeat):
            floor.run(steps)
            timer.run(steps)
    finally:
        floor.close()
        timer.close()
    return floor, timer


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="steps per run (default 20000)")
    parser.add_argument("--repeat", type=int, default=7, help="runs per FMU; the best is shown (default 7)")
    parser.add_argument("--model", action="append", help="only these models (the floor is always measured)")
    parser.add_argument("--fmi", choices=("2", "3", "both"), default="both")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    versions = (2, 3) if args.fmi == "both" else (int(args.fmi),)
    models = args.model or [m for m in fmus.available() if m != FLOOR_MODEL]

    print(f"us per communication step (set inputs + doStep + get outputs, fmpy ctypes, "
          f"best of {args.repeat} x {args.steps} steps, each model alternated with the floor {FLOOR_MODEL})")
    print(f"{'model':<16} {'FMI':>3} {'in':>3} {'out':>4} {'h [s]':>8} {'us/step':>9} {'floor':>7} {'x floor':>8}")
    for fmi in versions:
        for model in models:
            try:
                floor, timer = compare_with_floor(model, fmi, args.steps, args.repeat)
            except Exception as exc:  # noqa: BLE001 - report and continue with the others
                print(f"{model:<16} {fmi:>3}  failed: {exc}")
                continue
            print(f"{model:<16} {fmi:>3} {timer.n_in:>3} {timer.n_out:>4} {timer.h:>8.4g} "
                  f"{timer.best:>9.3f} {floor.best:>7.3f} {timer.best / floor.best:>8.2f}")

    try:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        accuracy = importlib.import_module("plant_accuracy")
    except ModuleNotFoundError as exc:
        if exc.name != "plant_accuracy":
            raise
        return 0
    if hasattr(accuracy, "accuracy_figures"):
        print("\nplant accuracy (bench/plant_accuracy.py)")
        for fmi in versions:
            figures = accuracy.accuracy_figures(fmi=fmi)
            print("  " + ", ".join(f"{k} = {v:.3g}" if isinstance(v, float) else f"{k} = {v}"
                                   for k, v in figures.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
