"""Benchmark: microseconds per 2 ms step of the full 2-DOF system with a controller in process.

Prints, for the default scenario's system (plant + 2 amplifiers + 2 strain gauges + 2 encoders,
Fig. 9 disturbance on sg1) with the controller in this process:

* ``master``    wall time per communication step of an uninstrumented run;
* ``raw calls`` the sum, per step, of the raw fmpy low-level FMI calls (fmi2SetReal, fmi2DoStep,
  fmi2GetReal ... through the ctypes function pointers) that the master makes, each timed with
  ``perf_counter`` in an instrumented rerun of the same scenario (same FMUs, same process);
* ``controller`` the time per step spent in the control law's ``step``;
* the real-time factor (2 ms / master time) and master / raw-call ratios, against the targets
  >= 50x real time and <= 2x the raw-call sum.

Each figure is the best of ``--repeat`` runs, the one least disturbed by other processes.

Run: ``python bench/closed_loop.py [--duration S] [--controller NAME] [--fmi 2|3] [--repeat N]``.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

from cosim.master import Master
from cosim.scenario import default_system, make_port


class _Timed:
    """Wrap a callable, accumulating the time spent in it (also into ``also``)."""

    def __init__(self, fn, bucket: list[float], counter: list[int], also: list[float] | None = None) -> None:
        self.fn = fn
        self.bucket = bucket
        self.counter = counter
        self.also = also if also is not None else [0.0]
        for attr in ("argtypes", "restype"):
            if hasattr(fn, attr):
                setattr(self, attr, getattr(fn, attr))

    def __call__(self, *args):
        t0 = time.perf_counter()
        r = self.fn(*args)
        dt = time.perf_counter() - t0
        self.bucket[0] += dt
        self.also[0] += dt
        self.counter[0] += 1
        return r


class _InstrumentedMaster(Master):
    """A Master whose raw FMI function pointers are wrapped by timers (before the closures bind them)."""

    def _load(self) -> None:
        super()._load()
        self.raw_time = [0.0]
        self.raw_calls = [0]
        self.per_function: dict[str, list[float]] = defaultdict(lambda: [0.0])
        for inst in self.instances.values():
            mine = self.per_function[f"{inst.name} set/get"]
            functions = inst.fmu._functions
            for name in list(functions):
                if name[4:7] in ("Set", "Get") and not name.endswith(("Status", "FMUstate", "FMUState",
                                                                      "DebugLogging")):
                    functions[name] = _Timed(functions[name], self.raw_time, self.raw_calls, mine)
            for name in ("fmi2DoStep", "fmi3DoStep"):
                if name in inst.fmu._functions:
                    inst.fmu._functions[name] = _Timed(inst.fmu._functions[name], self.raw_time, self.raw_calls,
                                                       self.per_function[f"{inst.name} doStep"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=14.0, help="simulated time per run [s]")
    ap.add_argument("--controller", default=None, help="control law (default: foc, else the PD test port)")
    ap.add_argument("--fmi", type=int, default=2, choices=[2, 3])
    ap.add_argument("--repeat", type=int, default=3, help="runs of each kind (the best is reported: least disturbed by other load)")
    args = ap.parse_args()

    system = default_system(fmi=args.fmi)
    system.settings.stop_time = max(system.settings.stop_time, args.duration)
    port, controller = make_port(system, args.controller)
    h = system.settings.step_size

    walls: list[float] = []
    cpus: list[float] = []
    raws: list[float] = []
    ctrls: list[float] = []
    breakdowns: list[dict[str, float]] = []
    inner = port.exchange if port is not None else None
    with Master(system) as master, _InstrumentedMaster(system) as inst_master:
        for _ in range(args.repeat):
            # uninstrumented run: the master's own time per step (wall and CPU of this process)
            c0 = time.process_time()
            r = master.run(port, duration=args.duration)
            cpus.append(1e6 * (time.process_time() - c0) / r.metadata["steps_done"])
            walls.append(r.metadata["us_per_step"])
            steps = r.metadata["steps_done"]
            # instrumented rerun of the same scenario: every raw FMI call and the law timed
            ctrl_time, ctrl_calls = [0.0], [0]
            if port is not None:
                port.exchange = _Timed(inner, ctrl_time, ctrl_calls)  # bound once per run by the master
            inst_master.raw_time[0], inst_master.raw_calls[0] = 0.0, 0
            for v in inst_master.per_function.values():
                v[0] = 0.0
            r2 = inst_master.run(port, duration=args.duration)
            if port is not None:
                port.exchange = inner
            assert r2.metadata["steps_done"] == steps
            raws.append(1e6 * inst_master.raw_time[0] / steps)
            ctrls.append(1e6 * ctrl_time[0] / max(ctrl_calls[0], 1))
            breakdowns.append({k: 1e6 * v[0] / steps for k, v in inst_master.per_function.items()})
        calls_per_step = inst_master.raw_calls[0] / steps
    best = min(range(args.repeat), key=lambda i: raws[i])
    breakdown = breakdowns[best]
    master_us = min(walls)
    raw_us = min(raws)
    ctrl_us = min(ctrls)
    rtf = (h * 1e6) / master_us
    print(f"system          : {system.name} (7 FMUs, FMI {args.fmi}, {system.settings.algorithm}, Ts = {h * 1e3:g} ms)")
    print(f"controller      : {controller} (in process)")
    print(f"steps           : {steps} x {args.repeat} runs ({args.duration:g} s simulated each)")
    print(f"master          : {master_us:8.2f} us/step wall (best of {args.repeat}; runs: {', '.join(f'{w:.1f}' for w in walls)})")
    print(f"                  {min(cpus):8.2f} us/step CPU time of this process (best; runs: {', '.join(f'{c:.1f}' for c in cpus)})")
    print(f"raw FMI calls   : {raw_us:8.2f} us/step ({calls_per_step:.1f} calls/step, timed one by one; runs: {', '.join(f'{x:.1f}' for x in raws)})")
    for key, us in sorted(breakdown.items(), key=lambda kv: -kv[1]):
        print(f"    {key:22s}: {us:6.2f} us/step")
    print(f"controller step : {ctrl_us:8.2f} us/step")
    print(f"master overhead : {master_us - raw_us - ctrl_us:8.2f} us/step (master - raw calls - controller)")
    print(f"real-time factor: {rtf:8.1f} x   (target >= 50 x)")
    print(f"master/raw      : {master_us / raw_us:8.2f}     (target <= 2; with the controller's own time)")
    print(f"(master-ctrl)/raw: {(master_us - ctrl_us) / raw_us:7.2f}     (the master's own cost vs the raw calls)")
    print(f"real-time factor without the controller: {(h * 1e6) / (master_us - ctrl_us):.1f} x")
    try:
        import os

        print(f"load average    : {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (timings inflate under load)")
    except OSError:
        pass


if __name__ == "__main__":
    main()
