"""Campaign throughput: runs/minute with 1 and 2 local workers and with Dask on 2 local workers.

Prints, for one 24-run campaign (2-DOF robot, FOC, 4 s runs, offset x noise x 2 repeats):

* runs per minute (wall clock of `campaigns.run_campaign`, pool / cluster start-up included, and
  in steady state: from the first to the last finished run);
* speed-ups of 2 local workers and of Dask (2 workers) over 1 local worker
  (targets of the issue: >= 1.8x local, >= 1.6x Dask). Dask: the first campaign on workers
  started with ``--preload campaigns.dask_preload`` (as docs/campaigns.md recommends: they import
  what a run needs when they start), then, for comparison, on workers started without it (the
  executor then warms them, ~2 s of imports each, in parallel, inside the campaign's time) and a
  second campaign on those, now warm, workers;
* per-run overhead as a fraction of the wall time: ``1 - sum(run compute time) / (workers x wall)``
  overall, and ``1 - median(run time) (n - 1) / (workers x steady wall)`` in steady state (the
  run compute time is measured inside the worker and includes law construction and metrics);

and the wall time of the full built-in ``robustness-map`` campaign on 2 local workers
(``--skip-map`` to leave it out). No assertions: figures only.

Every configuration is measured in ``--rounds`` rounds (default 3) and each speed-up is taken
against the same round's 1-worker figure; the medians are printed (this 2-core VM's throughput
drifts by tens of per cent over minutes).

Usage: ``python bench/campaign.py [--skip-map] [--runs-duration 4.0] [--rounds 3]``
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from campaigns import CampaignSpec, run_campaign  # noqa: E402
from campaigns.executors import DaskExecutor, LocalPoolExecutor  # noqa: E402
from campaigns.library import load_campaign  # noqa: E402


def bench_spec(duration: float) -> CampaignSpec:
    return CampaignSpec.from_dict({
        "campaign": {"name": "bench", "seed": 1, "repeats": 2, "record": False},
        "base": {"robot": "2dof", "controller": "foc", "duration": duration, "move_start": 0.2,
                 "move_duration": 1.0, "ss_window": 0.5},
        "grid": {"offset": [0.0, 0.002, 0.004, 0.006, 0.008, 0.01], "noise_sigma": [0.0, 5e-4]},
    })


class Timer:
    """Progress callback recording the time of every finished run."""

    def __init__(self) -> None:
        self.t0 = time.perf_counter()
        self.times: list[float] = []

    def __call__(self, done: int, total: int, row: dict | None) -> None:
        if row is not None:
            self.times.append(time.perf_counter() - self.t0)


def measure(label: str, spec: CampaignSpec, executor, workers: int) -> dict:
    out = Path(tempfile.mkdtemp(prefix="flexlink-bench-"))
    timer = Timer()
    t0 = time.perf_counter()
    res = run_campaign(spec, out, executor=executor, progress=timer)
    wall = time.perf_counter() - t0
    shutil.rmtree(out, ignore_errors=True)
    n = len(res.rows)
    compute = sum(r.get("wall_s", 0.0) for r in res.rows)
    median = sorted(r.get("wall_s", 0.0) for r in res.rows)[n // 2]   # the first run of a worker is slower
    steady = (timer.times[-1] - timer.times[0]) if len(timer.times) > 1 else wall
    fig = {
        "label": label, "runs": n, "wall_s": wall, "runs_per_min": 60 * n / wall,
        "steady_runs_per_min": 60 * (n - 1) / steady if steady > 0 else float("nan"),
        "run_s": compute / n, "overhead_fraction": 1.0 - compute / (workers * wall),
        "steady_overhead_fraction": 1.0 - median * (n - 1) / (workers * steady) if steady > 0 else float("nan"),
        "median_run_s": median,
        "failed": len(res.failed),
    }
    print(f"{label:<22} {n} runs in {wall:6.2f} s: {fig['runs_per_min']:6.1f} runs/min "
          f"(steady {fig['steady_runs_per_min']:6.1f}), run mean {fig['run_s'] * 1e3:6.1f} ms / median "
          f"{median * 1e3:6.1f} ms, "
          f"overhead {100 * fig['overhead_fraction']:5.1f} % (steady {100 * fig['steady_overhead_fraction']:5.1f} %)")
    return fig


def start_dask(preload: bool) -> tuple[str, list[subprocess.Popen]]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "cwd": ROOT, "env": env}
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", str(port), "--no-dashboard"], **quiet),
             subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", f"tcp://127.0.0.1:{port}",
                               "--nworkers", "2", "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                               *(["--preload", "campaigns.dask_preload"] if preload else [])],
                              **quiet)]
    address = f"tcp://127.0.0.1:{port}"
    from distributed import Client

    deadline = time.monotonic() + 60
    while True:
        try:
            with Client(address, timeout=5) as c:
                c.wait_for_workers(2, timeout=30)
                # the cluster is up and idle, as a user's would be before a campaign; the executor
                # itself warms the workers (imports) at the start of the campaign, inside the timing
            return address, procs
        except (OSError, TimeoutError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def stop_dask(address: str, procs: list[subprocess.Popen]) -> None:
    from distributed import Client

    try:
        with Client(address, timeout=5) as c:
            c.shutdown()
    except Exception:  # noqa: BLE001
        pass
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()


def one_round(spec: CampaignSpec) -> tuple[dict, list[tuple[dict, float]]]:
    """1 local worker, then 2, Dask with --preload, Dask without (first and second campaign)."""
    one = measure("local, 1 worker", spec, LocalPoolExecutor(1), 1)
    two = measure("local, 2 workers", spec, LocalPoolExecutor(2), 2)
    address, procs = start_dask(preload=True)
    try:
        dk = measure("dask, 2 workers", spec, DaskExecutor(address), 2)
    finally:
        stop_dask(address, procs)
    address, procs = start_dask(preload=False)
    try:
        cold = measure("dask, no --preload", spec, DaskExecutor(address), 2)
        warm = measure("dask, 2nd campaign", spec, DaskExecutor(address), 2)
    finally:
        stop_dask(address, procs)
    return one, [(two, 1.8), (dk, 1.6), (cold, 1.6), (warm, 1.6)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-map", action="store_true", help="do not run the full robustness-map campaign")
    ap.add_argument("--runs-duration", type=float, default=4.0, help="simulated seconds per run")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of all configurations (speed-ups: median)")
    args = ap.parse_args()
    spec = bench_spec(args.runs_duration)
    print(f"machine: {os.cpu_count()} cores; campaign: {len(spec.runs())} runs of {args.runs_duration} s "
          f"(2-DOF, FOC, Ts = 2 ms); {args.rounds} rounds, each speed-up against the same round's 1 worker")
    table: dict[str, list[tuple[float, float]]] = {}
    targets: dict[str, float] = {}
    for k in range(args.rounds):
        print(f"round {k + 1}:", flush=True)
        one, others = one_round(spec)
        for fig, target in others:
            targets[fig["label"]] = target
            table.setdefault(fig["label"], []).append((fig["runs_per_min"] / one["runs_per_min"],
                                                       fig["steady_runs_per_min"] / one["steady_runs_per_min"]))
    for label, ratios in table.items():
        sp = statistics.median(r[0] for r in ratios)
        st = statistics.median(r[1] for r in ratios)
        spread = ", ".join(f"{r[0]:4.2f}" for r in ratios)
        print(f"speed-up {label:<18} {sp:4.2f}x overall (rounds: {spread}), {st:4.2f}x steady "
              f"(target >= {targets[label]}x)")
    if not args.skip_map:
        full = load_campaign("robustness-map")
        full.record = False
        print(f"robustness-map: {len(full.runs())} runs on 2 local workers ...", flush=True)
        measure("robustness-map", full, LocalPoolExecutor(2), 2)


if __name__ == "__main__":
    main()
