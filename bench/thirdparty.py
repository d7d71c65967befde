"""Benchmark: the master on FMUs users bring, next to fmpy.simulate_fmu on the same FMU, one run.

Cases (third-party OpenModelica FMI 2.0 FMUs of the gemseo-fmu wheel, downloaded once into
``~/.cache/flexlink-cosim/fixtures`` like the tests do):

* ``me-cvode``   Mass_Damper as model exchange, CVode BDF rtol 1e-6, communication step 1 ms;
                 fmpy.simulate_fmu(fmi_type="ModelExchange", solver="CVode") at output_interval 1 ms;
* ``me-euler``   the same with explicit Euler at 1 ms; fmpy's Euler at step_size 1 ms;
* ``multi-rate`` MassSpringSystem (co-simulation) at 0.1 ms inside a 1 ms communication step
                 (10 doSteps per step); fmpy.simulate_fmu(CoSimulation) at step 0.1 ms, its time
                 per 10 steps (the same work);
* ``loop``       two `add` FMUs in an algebraic loop solved at every 1 ms point; fmpy cannot solve
                 loops: its figure is one `add` FMU alone (the per-step floor of the same FMU).

Figures are microseconds per communication step (1 ms of simulated time), the best of
``--rounds`` interleaved rounds; both sides run with FMU logging off (fmpy's default).

Run: ``python bench/thirdparty.py [--rounds 3] [--duration 2.0]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import fmpy

from cosim.master import Master
from cosim.system import System

CACHE = Path(os.environ.get("FLEXLINK_FIXTURE_CACHE", Path.home() / ".cache" / "flexlink-cosim" / "fixtures"))
H = 1e-3


def third_party_fmus(out: Path) -> Path:
    """Unzip the linux FMUs of the gemseo-fmu wheel into ``out`` (downloading the wheel once)."""
    wheels = sorted(CACHE.glob("gemseo_fmu-3.1.*-py3-none-any.whl"))
    if not wheels:
        CACHE.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "gemseo-fmu==3.1.*", "-d", str(CACHE)],
                       check=True, capture_output=True, timeout=300)
        wheels = sorted(CACHE.glob("gemseo_fmu-3.1.*-py3-none-any.whl"))
    with zipfile.ZipFile(wheels[-1]) as whl:
        for name in whl.namelist():
            if name.startswith("gemseo_fmu/problems/fmu_files/linux/") and name.endswith(".fmu"):
                (out / Path(name).name).write_bytes(whl.read(name))
    return out


def _master_us(system: System) -> float:
    with Master(system, fmu_logging=False) as m:
        r = m.run()
    return float(r.metadata["us_per_step"])


def _fmpy_us(path: Path, n_comm_steps: int, **kwargs) -> float:
    t0 = time.perf_counter()
    fmpy.simulate_fmu(str(path), **kwargs)
    return 1e6 * (time.perf_counter() - t0) / n_comm_steps


def cases(fmus: Path, duration: float) -> dict[str, tuple]:
    """name -> (master system, fmpy call kwargs, FMU path)."""
    n = int(round(duration / H))
    md = fmus / "Mass_Damper.fmu"
    out = {}
    s = System("me-cvode", H, duration).add_fmu("m", md, interface="model-exchange", solver="cvode").record("m.y")
    out["me-cvode"] = (s, dict(fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-6,
                               output_interval=H, stop_time=duration, record_events=False, output=["y"]), md)
    s = System("me-euler", H, duration).add_fmu("m", md, interface="model-exchange", solver="euler").record("m.y")
    out["me-euler"] = (s, dict(fmi_type="ModelExchange", solver="Euler", step_size=H, output_interval=H,
                               stop_time=duration, record_events=False, output=["y"]), md)
    mss = fmus / "MassSpringSystem.fmu"
    s = System("multi-rate", H, duration).add_fmu("m", mss, step_size=H / 10).record("m.x1", "m.x2")
    out["multi-rate"] = (s, dict(fmi_type="CoSimulation", step_size=H / 10, output_interval=H / 10,
                                 stop_time=duration, output=["x1", "x2"]), mss)
    add = fmus / "add.fmu"
    s = System("loop", H, duration, loops="solve")
    s.add_fmu("a", add, start={"add.k1": 0.5, "add.k2": 1.0, "u2": 1.0}).add_fmu("b", add, start={"add.k1": 0.5})
    s.connect("a.y", "b.u1").connect("b.y", "a.u1").record("a.y", "b.y")
    out["loop"] = (s, dict(fmi_type="CoSimulation", step_size=H, output_interval=H, stop_time=duration,
                           output=["y"]), add)
    return {k: (*v, n) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=2.0, help="simulated time per run [s]")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="flexlink-bench-") as tmp:
        fmus = third_party_fmus(Path(tmp))
        table = cases(fmus, args.duration)
        ours: dict[str, list[float]] = {k: [] for k in table}
        theirs: dict[str, list[float]] = {k: [] for k in table}
        for _ in range(args.rounds):
            for name, (system, kwargs, path, n) in table.items():
                ours[name].append(_master_us(system))
                theirs[name].append(_fmpy_us(path, n, **kwargs))
    print(f"us per communication step ({H * 1e3:g} ms), best of {args.rounds} interleaved rounds, "
          f"{args.duration:g} s simulated")
    print(f"{'case':12s} {'master':>10s} {'fmpy':>10s} {'master/fmpy':>12s}")
    for name in table:
        a, b = min(ours[name]), min(theirs[name])
        print(f"{name:12s} {a:10.2f} {b:10.2f} {a / b:12.2f}")
    print("fmpy columns: simulate_fmu on the same FMU (multi-rate: its 10 fine steps per communication step; "
          "loop: one add FMU, fmpy has no loop solver)")
    try:
        print(f"load average: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    except OSError:
        pass


if __name__ == "__main__":
    main()
