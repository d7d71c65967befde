"""Benchmark: microseconds per 2 ms step of the full 2-DOF system with a controller in process.

For the default scenario's system (plant + 2 amplifiers + 2 strain gauges + 2 encoders, Fig. 9
disturbance on sg1) with the controller (FOC by default) in this process, FMI 2 and FMI 3:

* ``master``      wall time per communication step of an uninstrumented run with the C step
                  kernel (the default), and the real-time factor (targets <= 15 us, >= 130x);
* ``python path`` the same with ``Master(kernel=False)``, the reference;
* ``controller``  the law's ``step`` per step, and ``kernel`` the time inside the kernel's calls,
                  both timed in an instrumented rerun of the same scenario (the timers' own cost
                  measured and subtracted); ``master / (controller + kernel)`` is the Python glue
                  left per step (target <= 1.3);
* ``raw calls``   for the Python path: the sum per step of the raw FMI calls it makes, each timed.

Each figure is the best of ``--repeat`` runs, the one least disturbed by other processes.

Run: ``python bench/closed_loop.py [--duration S] [--controller NAME] [--fmi 2 3] [--repeat N]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from cosim.master import Master  # noqa: E402
from cosim.scenario import default_system, make_port  # noqa: E402


def _timer_cost() -> float:
    """Seconds one pair of perf_counter calls around a call adds (subtracted from timed sums)."""
    n = 200_000
    t0 = time.perf_counter()
    for _ in range(n):
        a = time.perf_counter()
        _ = time.perf_counter() - a
    return (time.perf_counter() - t0) / n


class _Timed:
    """Wrap a callable, accumulating the time spent in it."""

    def __init__(self, fn) -> None:
        self.fn = fn
        self.total = 0.0
        self.calls = 0
        for attr in ("argtypes", "restype"):
            if hasattr(fn, attr):
                setattr(self, attr, getattr(fn, attr))

    def __call__(self, *args):
        t0 = time.perf_counter()
        r = self.fn(*args)
        self.total += time.perf_counter() - t0
        self.calls += 1
        return r


class _KernelTimed(Master):
    """A Master (kernel path) whose kernel calls are timed."""

    def _kernel_for(self, *args, **kwargs):
        kern = super()._kernel_for(*args, **kwargs)
        self.kernel_timer = _Timed(kern.advance)
        kern.advance = self.kernel_timer
        return kern


class _RawTimed(Master):
    """A Master (Python path) whose raw FMI function pointers are timed (before the closures bind them)."""

    def _load(self) -> None:
        super()._load()
        self.timers: list[_Timed] = []
        for inst in self.instances.values():
            functions = inst.fmu._functions
            for name in list(functions):
                if name[4:7] in ("Set", "Get") and not name.endswith(("Status", "FMUstate", "FMUState", "DebugLogging")) \
                        or name.endswith("DoStep"):
                    functions[name] = _Timed(functions[name])
                    self.timers.append(functions[name])


def measure(fmi: int, controller: str | None, duration: float, repeat: int) -> dict[str, float]:
    system = default_system(fmi=fmi)
    system.settings.stop_time = max(system.settings.stop_time, duration)
    port, name = make_port(system, controller)
    cost = _timer_cost()
    inner = port.exchange
    out: dict[str, list[float]] = {k: [] for k in ("master", "python", "controller", "kernel", "raw")}
    with Master(system) as fast, Master(system, kernel=False) as slow, _KernelTimed(system) as timed, \
            _RawTimed(system, kernel=False) as raw:
        for _ in range(repeat):
            r = fast.run(port, duration=duration)
            steps = r.metadata["steps_done"]
            out["master"].append(r.metadata["us_per_step"])
            out["python"].append(slow.run(port, duration=duration).metadata["us_per_step"])
            ctrl = _Timed(inner)
            port.exchange = ctrl  # the master binds port.exchange once per run
            timed.run(port, duration=duration)
            port.exchange = inner
            k = timed.kernel_timer
            out["controller"].append(1e6 * (ctrl.total - ctrl.calls * cost) / steps)
            out["kernel"].append(1e6 * (k.total - k.calls * cost) / steps)
            for t in raw.timers:
                t.total, t.calls = 0.0, 0
            raw.run(port, duration=duration)
            out["raw"].append(1e6 * sum(t.total - t.calls * cost for t in raw.timers) / steps)
    port.close()
    best = {k: min(v) for k, v in out.items()}
    best["steps"] = steps
    best["controller_name"] = name
    best["runs"] = out
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=14.0, help="simulated time per run [s]")
    ap.add_argument("--controller", default=None, help="control law (default: foc, else the PD test port)")
    ap.add_argument("--fmi", type=int, nargs="+", default=[2, 3], choices=[2, 3])
    ap.add_argument("--repeat", type=int, default=3, help="runs of each kind (the best is reported)")
    args = ap.parse_args()
    h_us = 2000.0
    for fmi in args.fmi:
        b = measure(fmi, args.controller, args.duration, args.repeat)
        runs = b["runs"]
        print(f"FMI {fmi}: default scenario (7 FMUs, Ts = 2 ms), controller {b['controller_name']} in process, "
              f"{b['steps']} steps x {args.repeat} runs")
        print(f"  master (C kernel) : {b['master']:7.2f} us/step, {h_us / b['master']:6.1f}x real time "
              f"(targets <= 15 us, >= 130x; runs {', '.join(f'{x:.1f}' for x in runs['master'])})")
        print(f"  python path       : {b['python']:7.2f} us/step ({b['python'] / b['master']:.1f}x the kernel's)")
        print(f"  controller step   : {b['controller']:7.2f} us/step")
        print(f"  kernel calls      : {b['kernel']:7.2f} us/step")
        print(f"  master/(controller+kernel) = {b['master'] / (b['controller'] + b['kernel']):.2f}   (target <= 1.3)")
        print(f"  raw FMI calls of the python path: {b['raw']:.2f} us/step "
              f"(python path / raw = {b['python'] / b['raw']:.2f})")
    try:
        print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (timings inflate under load)")
    except OSError:
        pass


if __name__ == "__main__":
    main()
