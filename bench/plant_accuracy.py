"""Accuracy of the plant FMUs against independent scipy references.

Prints, for FlexLink2DOF at 2 ms communication steps over 5 s without friction, the largest
deviation of the angle outputs from a ``solve_ivp`` (DOP853, rtol 1e-11) solution of the
sympy-derived oracle in ``tests/fmus/plant_reference.py`` (motors locked and motors free), and
the relative drift of the payload energy with the motors locked. ``accuracy_figures()`` returns
the same numbers for ``bench/fmu_step.py``.

Run: ``python bench/plant_accuracy.py [--fmi 2|3]``
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parent.parent
for _p in (_ROOT, _ROOT / "tests" / "fmus"):  # checkout root (if not installed), the oracle
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import fmus  # noqa: E402
from plant_reference import Params2DOF, PlantRunner, payload_energy, simulate_2dof  # noqa: E402

logger = logging.getLogger(__name__)

STATE = ["phi1", "phi2", "dphi1", "dphi2", "theta1", "theta2", "dtheta1", "dtheta2"]
ANGLES = ["phi1", "phi2", "theta1", "theta2"]
START = {"theta1_0": 0.2, "theta2_0": 0.3, "phi1_0": 0.1, "phi2_0": 0.15}


def _run(fmi: int, locked: bool, step: float, stop: float) -> tuple[dict, Params2DOF]:
    params = dict(Gamma_nlc1=0.0, Gamma_nlc2=0.0, start_at_equilibrium=False, motors_locked=locked, **START)
    with PlantRunner(fmus.path("FlexLink2DOF", fmi=fmi), params, fmi=fmi) as r:
        out = r.run(int(round(stop / step)), step, STATE)
        p = Params2DOF(**{k: r.get(k) for k in ("l", "m_t", "kappa", "g", "J1", "J2", "v1", "v2")})
    return out, p


def accuracy_figures(fmi: int = 2, step: float = 0.002, stop: float = 5.0) -> dict:
    """Accuracy of FlexLink2DOF (friction off, non-equilibrium start) over ``stop`` seconds.

    Returns
    -------
    dict
        ``max_dev_locked_rad``, ``max_dev_free_rad``: largest |angle - reference| over the
        angles phi1, phi2, theta1, theta2; ``energy_drift_rel``: max |E - E0| / |E0| of the
        payload energy with the motors locked; plus ``step_s``, ``stop_s``, ``fmi``.
    """
    figures: dict = {"fmi": fmi, "step_s": step, "stop_s": stop}
    y0 = [START["phi1_0"], START["phi2_0"], 0.0, 0.0, START["theta1_0"], START["theta2_0"], 0.0, 0.0]
    for locked, key in ((True, "max_dev_locked_rad"), (False, "max_dev_free_rad")):
        out, p = _run(fmi, locked, step, stop)
        ref = simulate_2dof(p, y0, out["time"], motors_locked=locked)
        figures[key] = float(max(np.max(np.abs(out[n] - ref[:, STATE.index(n)])) for n in ANGLES))
        if locked:
            E = payload_energy(p, out["phi1"], out["phi2"], out["dphi1"], out["dphi2"],
                               out["theta1"], out["theta2"])
            figures["energy_drift_rel"] = float(np.max(np.abs(E - E[0])) / abs(E[0]))
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmi", type=int, choices=(2, 3), default=2)
    args = parser.parse_args(argv)
    f = accuracy_figures(fmi=args.fmi)
    print(f"FlexLink2DOF (FMI {f['fmi']}), {f['stop_s']:g} s at {f['step_s'] * 1e3:g} ms steps, friction off:")
    print(f"  max angle deviation from solve_ivp, motors locked: {f['max_dev_locked_rad']:.3e} rad")
    print(f"  max angle deviation from solve_ivp, motors free:   {f['max_dev_free_rad']:.3e} rad")
    print(f"  payload energy drift, motors locked:               {f['energy_drift_rel']:.3e} (relative)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
