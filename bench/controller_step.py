"""Microseconds per control step of every control law, next to one plant FMU step (same run).

Each law is stepped ``--steps`` times on measurements of a plausible closed-loop state (the 2-DOF
laws at rest on their initial reference, the 1-DOF laws in free motion), through its default
trajectory's move. The plant cost is one communication step of the FMU through fmpy's low-level
calls with preallocated ctypes buffers: ``fmi2SetReal`` (inputs) + ``fmi2DoStep`` + ``fmi2GetReal``
(four outputs), at the law's sampling period.

Run::

    python bench/controller_step.py [--steps 20000] [--json]
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import shutil
import tempfile
import time

import numpy as np


def law_cost(name: str, steps: int) -> float:
    """Median over 5 repeats of the mean wall time of one ``step`` [us]."""
    from controller.registry import LAWS_2DOF, make_law

    law = make_law(name)
    if name in LAWS_2DOF:
        r = law.robot
        th2 = math.asin(r.Kg / r.Ka)
        meas = np.array([0.0, th2, 0.0, r.kappa * math.sin(th2)])
    else:
        meas = np.array([0.0, 0.0])
    out = np.zeros(len(law.commands))
    ts = law.sample_time
    # measurements follow the reference loosely so the move's code path (retuning, mu^-1) runs
    ref = law.trajectory.evaluate(np.arange(steps) * ts)[:, 0, :]
    rows = np.tile(meas, (steps, 1))
    rows[:, 0] += ref[:, 0]
    if name in LAWS_2DOF:
        rows[:, 1] += ref[:, 1]
    best = []
    for _ in range(5):
        law.reset()
        t0 = time.perf_counter()
        for k in range(steps):
            law.step(k * ts, rows[k], out)
        best.append((time.perf_counter() - t0) / steps * 1e6)
    return float(np.median(best))


def fmu_step_cost(model: str, inputs: list[str], outputs: list[str], step: float, steps: int) -> float:
    """Mean wall time of set inputs + doStep + get outputs of ``model`` through fmpy low-level calls [us]."""
    import fmpy
    from fmpy.fmi2 import FMU2Slave

    import fmus

    path = fmus.path(model, fmi=2)
    md = fmpy.read_model_description(str(path))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    tmp = tempfile.mkdtemp(prefix="bench-ctl-")
    try:
        unzip = fmpy.extract(str(path), unzipdir=tmp)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        n_in, n_out = len(inputs), len(outputs)
        vr_in = (ctypes.c_uint * n_in)(*[vrs[n] for n in inputs])
        vr_out = (ctypes.c_uint * n_out)(*[vrs[n] for n in outputs])
        val_in = (ctypes.c_double * n_in)()
        val_out = (ctypes.c_double * n_out)()
        set_real = fmu.fmi2SetReal
        get_real = fmu.fmi2GetReal
        do_step = fmu.fmi2DoStep
        comp = fmu.component
        t = 0.0
        t0 = time.perf_counter()
        for k in range(steps):
            val_in[0] = 0.01 * math.sin(0.5 * t)
            set_real(comp, vr_in, n_in, val_in)
            do_step(comp, t, step, 1)
            get_real(comp, vr_out, n_out, val_out)
            t += step
        cost = (time.perf_counter() - t0) / steps * 1e6
        fmu.terminate()
        fmu.freeInstance()
        return cost
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()

    from controller.registry import LAWS_1DOF, LAWS_2DOF

    figures: dict[str, float] = {}
    for name in (*LAWS_2DOF, *LAWS_1DOF):
        figures[name] = law_cost(name, args.steps)
    plant2 = fmu_step_cost("FlexLink2DOF", ["tau1", "tau2"], ["theta1", "theta2", "Gamma_coup1", "Gamma_coup2"],
                           0.002, args.steps)
    plant1 = fmu_step_cost("FlexLink1DOF", ["tau"], ["theta_m", "Gamma_c", "theta_l", "F_contact"],
                           0.001, args.steps)
    if args.json:
        print(json.dumps({"law_us_per_step": figures,
                          "plant_fmu_us_per_step": {"FlexLink2DOF": plant2, "FlexLink1DOF": plant1}},
                         indent=2))
        return 0
    print(f"{'controller':<12} {'robot':<6} {'us/step':>8}   plant FMU step (fmpy low-level) us")
    for name, cost in figures.items():
        robot, plant = ("2-DOF", plant2) if name in LAWS_2DOF else ("1-DOF", plant1)
        print(f"{name:<12} {robot:<6} {cost:8.2f}   {plant:6.2f}")
    print(f"target: <= 15 us per control step; FlexLink2DOF step {plant2:.2f} us (Ts 2 ms), "
          f"FlexLink1DOF step {plant1:.2f} us (Ts 1 ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
