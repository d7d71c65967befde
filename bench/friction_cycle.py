"""The friction limit cycle of paper 1 Sec. VI-G: describing function vs the FMU simulation, both motors.

``python bench/friction_cycle.py`` prints, per motor, the describing-function prediction
(`controller.design.friction_cycle.predict_limit_cycle`) and the cycle measured on the FMU plant:

* ``hold``: the inner loops alone (``motor-only`` law) holding a reference at the middle of an encoder
  count, Coulomb friction on (Table I), noise off -- the system the describing function models (the
  validation of ``tests/controller/test_friction_cycle.py``: amplitude and period within 30 %);
* the same with the remedy (``dead_zone = "auto"``: the cycle must stop);
* ``experiment``: paper 1's Sec. VI-G scenario (offset 0.0034 and noise on both gauges) with FOC (56) and
  with ``foc-dz`` (information: there the sensor noise, not the quantisation, sets the error the stuck
  motor leaves).

``--json`` prints the same as JSON; ``--duration`` sets the hold length (default 420 s: two half-periods
of motor 2's cycle after its first slip).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from controller.laws.kinematics import theta_star  # noqa: E402
from controller.laws.robots import Robot2Dof  # noqa: E402
from controller.registry import make_law, remedy  # noqa: E402
from controller.trajectory import RestToRestTrajectory  # noqa: E402

ROBOT = Robot2Dof()
RECORD = ("plant.theta1", "plant.theta2", "plant.stuck1", "plant.stuck2", "amp1.u", "amp2.u",
          "sg1.Gamma_meas", "sg2.Gamma_meas", "plant.phi1", "plant.phi2")


def mid_count_target(phi: tuple[float, float] = (0.3, math.pi / 8), fraction: tuple[float, float] = (0.5, 0.5)
                     ) -> tuple[float, float]:
    """A tip target near ``phi`` whose joint references ``theta*`` (15) sit at ``fraction`` of an encoder count."""
    q = ROBOT.encoder_resolution
    th1, th2 = theta_star(ROBOT.Ka, ROBOT.Kg, phi[0], phi[1], 0.0, 0.0, 0.0, 0.0)
    p1 = phi[0] + (math.floor(th1 / q) + fraction[0]) * q - th1       # theta1* = phi1* at rest
    want2 = (math.floor(th2 / q) + fraction[1]) * q
    p2 = phi[1]
    for _ in range(30):                                                 # Newton on theta2*(phi2*)
        t2 = theta_star(ROBOT.Ka, ROBOT.Kg, p1, p2, 0.0, 0.0, 0.0, 0.0)[1]
        t2b = theta_star(ROBOT.Ka, ROBOT.Kg, p1, p2 + 1e-7, 0.0, 0.0, 0.0, 0.0)[1]
        p2 -= (t2 - want2) / ((t2b - t2) / 1e-7)
    return p1, p2


def hold_run(law_name: str = "motor-only", duration: float = 420.0, **law_kw: Any) -> dict[str, np.ndarray]:
    """The 2-DOF FMU system resting on a mid-count target under law ``law_name`` (friction on, no noise)."""
    from cosim.builtin import builtin_system
    from cosim.master import Master
    from cosim.port import LawPort

    p1, p2 = mid_count_target()
    traj = RestToRestTrajectory((p1, p2), [])
    system = builtin_system("flexlink2dof")
    system.settings.stop_time = duration
    system.set_start("plant.phi1_0", p1)
    system.set_start("plant.phi2_0", p2)
    system.record(*RECORD)
    law = make_law(law_name, trajectory=traj, **law_kw)
    with Master(system) as master:
        res = master.run(LawPort(law), duration=duration)
    data = {c: np.asarray(res[c]) for c in res.columns}
    data["time"] = np.asarray(res.time)
    return data


def experiment_run(law_name: str, duration: float = 120.0, seed: int = 21) -> dict[str, np.ndarray]:
    """Paper 1 Sec. VI-G: friction, offset 0.0034 and white noise (sigma 5e-4) on both gauges."""
    from cosim.builtin import builtin_system
    from cosim.master import Master
    from cosim.port import LawPort

    system = builtin_system("flexlink2dof")
    system.settings.stop_time = duration
    for i, g in enumerate(("sg1", "sg2")):
        for k, v in {"disturbance_unit": 1, "offset": 0.0034, "noise_type": 1, "noise_sigma": 5e-4,
                     "seed": seed + 1000 * i}.items():
            system.set_start(f"{g}.{k}", v)
    system.record(*RECORD)
    with Master(system) as master:
        res = master.run(LawPort(make_law(law_name)), duration=duration)
    data = {c: np.asarray(res[c]) for c in res.columns}
    data["time"] = np.asarray(res.time)
    return data


def measure_cycle(data: dict[str, np.ndarray], motor: int, t_min: float = 2.5, gap: float = 1.0) -> dict[str, Any]:
    """Slips (stick -> slip, grouped within ``gap`` s), the period (2 x the mean interval between
    successive slips after the first) and the amplitude (half the peak-to-peak of the compensated
    command ``q' = u - Gamma_meas / gain`` after the first slip) of motor ``motor``."""
    t = data["time"]
    stuck = data[f"plant.stuck{motor}"].astype(bool)
    starts = np.where(stuck[:-1] & ~stuck[1:])[0] + 1
    slips: list[float] = []
    for i in starts:
        if t[i] < t_min:
            continue
        if not slips or t[i] - slips[-1] > gap:
            slips.append(float(t[i]))
    gain = ROBOT.gain1 if motor == 1 else ROBOT.gain2
    qp = data[f"amp{motor}.u"] - data[f"sg{motor}.Gamma_meas"] / gain
    out: dict[str, Any] = {"slips": slips, "period_s": math.nan, "amplitude_V": math.nan,
                           "position_amplitude_rad": math.nan}
    if len(slips) >= 3:
        out["period_s"] = 2.0 * float(np.mean(np.diff(slips[1:])))
    if len(slips) >= 2:
        m = t >= slips[0] + 0.5
        out["amplitude_V"] = 0.5 * float(np.ptp(qp[m]))
        th = data[f"plant.theta{motor}"][m]
        q = ROBOT.encoder_resolution
        meas = np.floor(th / q) * q
        out["position_amplitude_rad"] = 0.5 * float(np.ptp(meas))
    return out


def figures(duration: float = 420.0, experiment: bool = True) -> dict[str, Any]:
    """Every figure the script prints, as plain data."""
    out: dict[str, Any] = {}
    pred = remedy("motor-only")
    t0 = time.perf_counter()
    plain = hold_run("motor-only", duration)
    fixed = hold_run("motor-only", duration, dead_zone="auto")
    for i, d in enumerate(pred):
        m = i + 1
        sim, sim_r = measure_cycle(plain, m), measure_cycle(fixed, m)
        out[f"hold motor {m}"] = {
            "predicted": {"amplitude_V": d.without.amplitude_V, "period_s": d.without.period_s,
                          "position_amplitude_rad": d.without.position_amplitude_rad},
            "simulated": sim,
            "amplitude_error": sim["amplitude_V"] / d.without.amplitude_V - 1.0,
            "period_error": sim["period_s"] / d.without.period_s - 1.0,
            "remedy": {"dead_zone": d.dead_zone, "gain_scale": d.gain_scale, "predicted_exists": d.with_remedy.exists,
                       "simulated_slips": sim_r["slips"], "static_error_bound": d.static_error_bound}}
    if experiment:
        designs = remedy("foc")
        for name in ("foc", "foc-dz"):
            data = experiment_run(name)
            for i, d in enumerate(designs):
                lc = d.without if name == "foc" else d.with_remedy
                out[f"experiment {name} motor {i + 1}"] = {
                    "predicted": {"exists": lc.exists, "amplitude_V": lc.amplitude_V, "period_s": lc.period_s},
                    "simulated": measure_cycle(data, i + 1),
                    "dead_zone": d.dead_zone if name == "foc-dz" else 0.0,
                    "gain_scale": d.gain_scale if name == "foc-dz" else 1.0}
    out["wall_s"] = time.perf_counter() - t0
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=420.0)
    ap.add_argument("--no-experiment", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    res = figures(args.duration, not args.no_experiment)
    if args.json:
        print(json.dumps(res, indent=1, default=float))
        return 0
    for key, val in res.items():
        if key == "wall_s":
            continue
        p, s = val["predicted"], val["simulated"]
        line = (f"{key:28s} predicted: amplitude {p.get('amplitude_V', math.nan):.3f} V, period "
                f"{p.get('period_s', math.nan):.4g} s | simulated: amplitude {s['amplitude_V']:.3f} V, period "
                f"{s['period_s']:.4g} s, {len(s['slips'])} slips")
        if "period_error" in val:
            line += f" | error: amplitude {100 * val['amplitude_error']:+.1f} %, period {100 * val['period_error']:+.1f} %"
            r = val["remedy"]
            line += (f"\n{'':28s} remedy dead zone {r['dead_zone']:.3g} rad, gain scale {r['gain_scale']:.3g}: "
                     f"predicted cycle {'exists' if r['predicted_exists'] else 'none'}, simulated "
                     f"{len(r['simulated_slips'])} slips; static error bound {r['static_error_bound']:.3g} rad")
        else:
            line += f" (dead zone {val['dead_zone']:.3g} rad, gain scale {val['gain_scale']:.3g})"
        print(line)
    print(f"({res['wall_s']:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
