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

``--scale 1000,10000`` (issue 15) measures, per campaign size, a short scenario (2-DOF, FOC, 0.2 s
simulated, random offset x noise, default compact series) on the local pool (2 workers) and on a
local Dask cluster (4 workers): runs per minute, the bookkeeping per run (worker-seconds not spent
in a run: ``(workers x wall - sum of run compute times) / n``), the client's CPU time per run,
the client's peak memory (each size in a fresh process) and the stored bytes per run; and the
robustness-map run at its default storage: bytes per run and the change of every metric against
``record = "metrics-only"`` (0: metrics are computed before storage). The bookkeeping is also given
in steady state (from the first finished run to the last, ``(workers x window - compute of those
runs) / (n - 1)``) with the fixed costs apart: start-up (pool or cluster warm-up, imports, first FMU
loads: until the first row, less that run's compute) and the final tables (``results.csv`` /
``.parquet``). With Dask the 4 workers share this machine's 2 cores with the scheduler and the
client, so their worker-seconds include waiting for a core. ``--resume-check`` also kills
a local campaign at 50 % and resumes it, counting the runs done twice.

Every configuration is measured in ``--rounds`` rounds (default 3) and each speed-up is taken
against the same round's 1-worker figure; the medians are printed (this 2-core VM's throughput
drifts by tens of per cent over minutes).

Usage: ``python bench/campaign.py [--skip-map] [--runs-duration 4.0] [--rounds 3]``;
``python bench/campaign.py --scale 1000,10000 [--scale-executors local,dask] [--resume-check] [--skip-map]``
(``--skip-map`` here: without the robustness-map storage line).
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


def start_dask(preload: bool, workers: int = 2) -> tuple[str, list[subprocess.Popen]]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "cwd": ROOT, "env": env}
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", str(port), "--no-dashboard", "--dashboard-address", "127.0.0.1:0"], **quiet),
             subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", f"tcp://127.0.0.1:{port}",
                               "--nworkers", str(workers), "--nthreads", "1", "--no-dashboard", "--dashboard-address",
                               "127.0.0.1:0", "--host", "127.0.0.1",
                               *(["--preload", "campaigns.dask_preload"] if preload else [])],
                              **quiet)]
    address = f"tcp://127.0.0.1:{port}"
    from distributed import Client

    deadline = time.monotonic() + 60
    while True:
        try:
            with Client(address, timeout=5) as c:
                c.wait_for_workers(workers, timeout=60)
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


def scale_spec(n: int) -> CampaignSpec:
    """The short scenario of the scale figures (about 6 ms of compute per run)."""
    from campaigns.spec import run_limit  # noqa: PLC0415

    with run_limit(max(n, 100_000)):
        return CampaignSpec.from_dict({
            "campaign": {"name": f"scale-{n}", "seed": 1},
            "base": {"robot": "2dof", "controller": "foc", "duration": 0.2, "move_start": 0.02,
                     "move_duration": 0.15, "ss_window": 0.03, "phi1_target": 0.05, "phi2_star": 0.05},
            "sample": {"method": "random", "n": n, "ranges": {"offset": [0.0, 0.01], "noise_sigma": [0.0, 1e-3]}},
        })


def scale_one(n: int, executor: str, workers: int) -> dict:
    """One campaign of ``n`` runs in this (fresh) process; returns the figures."""
    import resource  # noqa: PLC0415

    t_spec = time.perf_counter()
    spec = scale_spec(n)
    spec_s = time.perf_counter() - t_spec
    out = Path(tempfile.mkdtemp(prefix="flexlink-scale-"))
    procs: list[subprocess.Popen] = []
    try:
        if executor == "dask":
            address, procs = start_dask(preload=True, workers=workers)
            ex = DaskExecutor(address)
        else:
            ex = LocalPoolExecutor(workers)
        cpu0 = time.process_time()
        timer = Timer()
        t0 = time.perf_counter()
        res = run_campaign(spec, out, executor=ex, summarise=False, progress=timer)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - cpu0
        from campaigns.store import ResultsStore  # noqa: PLC0415

        compute = 0.0
        series = 0
        first_run = None
        for row in ResultsStore(out).iter_lines():        # completion order
            compute += row.get("wall_s", 0.0)
            series += row.get("series_bytes", 0) or 0
            if first_run is None:
                first_run = row.get("wall_s", 0.0)
        # steady state, from the first finished run to the last: start-up (pool, imports, first FMU
        # loads) and the final export are fixed costs, reported apart
        window = timer.times[-1] - timer.times[0]
        steady = (workers * window - (compute - first_run)) / (n - 1)
        startup = timer.times[0] - first_run
        tail = wall - timer.times[-1]
        ledger = (out / "rows.jsonl").stat().st_size
        counts = res.counts
    finally:
        if procs:
            stop_dask(address, procs)
        shutil.rmtree(out, ignore_errors=True)
    return {"runs": n, "executor": executor, "workers": workers, "wall_s": wall, "runs_per_min": 60 * n / wall,
            "compute_per_run_ms": 1e3 * compute / n, "bookkeeping_per_run_ms": 1e3 * (workers * wall - compute) / n,
            "steady_bookkeeping_per_run_ms": 1e3 * steady, "startup_s": startup, "export_s": tail,
            "client_cpu_per_run_ms": 1e3 * cpu / n, "client_peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            / 1024, "series_bytes_per_run": series / n, "ledger_bytes_per_run": ledger / n, "spec_s": spec_s,
            "counts": counts}


def resume_check(n: int, workers: int) -> dict:
    """Kill a local campaign of ``n`` runs (its process group, SIGKILL) at 50 %, resume, count redone runs."""
    import json  # noqa: PLC0415
    import signal  # noqa: PLC0415

    out = Path(tempfile.mkdtemp(prefix="flexlink-resume-"))
    spec_file = out.parent / f"{out.name}.toml"
    import tomli_w  # noqa: PLC0415

    spec_file.write_text(tomli_w.dumps(scale_spec(n).to_dict()))
    cmd = [sys.executable, "-m", "flexlink.cli", "campaign", "run", str(spec_file), "--out", str(out), "--workers",
           str(workers), "--max-runs", str(n)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    ledger = out / "rows.jsonl"
    while proc.poll() is None:
        time.sleep(1.0)
        if ledger.exists() and ledger.stat().st_size > 0:
            with open(ledger, "rb") as f:
                if sum(1 for _ in f) >= n // 2:
                    os.killpg(proc.pid, signal.SIGKILL)
                    break
    proc.wait()
    with open(ledger, "rb") as f:
        before = sum(1 for line in f if line.endswith(b"\n"))
    t0 = time.perf_counter()
    assert subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode == 0
    resume_s = time.perf_counter() - t0
    ids = [json.loads(line)["run_id"] for line in ledger.read_text().splitlines()]
    shutil.rmtree(out, ignore_errors=True)
    spec_file.unlink()
    return {"runs": n, "finished_before_kill": before, "lines": len(ids), "unique": len(set(ids)),
            "redone": len(ids) - len(set(ids)), "resume_s": resume_s}


def map_storage() -> None:
    """Bytes per robustness-map run at the default storage, and the change of every metric against
    ``record = "metrics-only"`` (7 controllers at the noisiest point of the map: 7 runs each way)."""
    import math  # noqa: PLC0415

    from campaigns.store import EXECUTION_COLUMNS  # noqa: PLC0415

    full = load_campaign("robustness-map")
    full.grid = {k: ([v[-1]] if k != "controller" else v) for k, v in full.grid.items()}
    rows = {}
    for mode in (True, "metrics-only", "all"):
        full.record = mode
        out = Path(tempfile.mkdtemp(prefix="flexlink-map-"))
        rows[mode] = run_campaign(full, out, executor=LocalPoolExecutor(2), summarise=False).rows
        shutil.rmtree(out, ignore_errors=True)
    sizes = [r["series_bytes"] for r in rows[True]]
    changed = 0
    compared = 0
    for a, b in zip(rows[True], rows["metrics-only"]):
        for k, v in a.items():
            if k in EXECUTION_COLUMNS or k.startswith("p.") or k in ("run_id", "index", "repeat", "error"):
                continue
            compared += 1
            w = b.get(k)
            same = (v == w) or (isinstance(v, float) and isinstance(w, float) and math.isnan(v) and math.isnan(w))
            changed += not same
    print(f"robustness-map storage (7 runs at offset 0.02, slope 0.01, noise 1e-3): default {statistics.mean(sizes) / 1e3:.1f} kB "
          f"per run (max {max(sizes) / 1e3:.1f} kB), record = 'all' {statistics.mean(r['series_bytes'] for r in rows['all']) / 1e3:.1f} kB, "
          f"legacy float64 npz ~1006 kB; metric and verdict values changed vs metrics-only: {changed} of {compared}")


def scale_main(sizes: list[int], executors: list[str], resume: bool) -> None:
    import json  # noqa: PLC0415

    for executor in executors:
        workers = 4 if executor == "dask" else 2
        for n in sizes:
            proc = subprocess.run([sys.executable, __file__, "--scale-one", str(n), "--executor", executor,
                                   "--workers", str(workers)], capture_output=True, text=True, cwd=ROOT)
            if proc.returncode != 0:
                print(f"{executor} {n}: failed\n{proc.stderr[-2000:]}")
                continue
            fig = json.loads(proc.stdout.strip().splitlines()[-1])
            print(f"{executor:<5} {workers} workers {n:>7,} runs: {fig['wall_s']:7.1f} s, {fig['runs_per_min']:8.0f} runs/min, "
                  f"compute {fig['compute_per_run_ms']:5.2f} ms/run, bookkeeping {fig['bookkeeping_per_run_ms']:5.2f} "
                  f"ms/run (steady {fig['steady_bookkeeping_per_run_ms']:5.2f} ms/run; start-up {fig['startup_s']:.1f} s, "
                  f"tables {fig['export_s']:.1f} s), client CPU {fig['client_cpu_per_run_ms']:5.2f} ms/run, client peak "
                  f"{fig['client_peak_mb']:6.0f} MB, series {fig['series_bytes_per_run'] / 1e3:5.1f} kB/run, "
                  f"ledger {fig['ledger_bytes_per_run'] / 1e3:4.1f} kB/run, spec check {fig['spec_s']:.1f} s, {fig['counts']}",
                  flush=True)
    if resume:
        for n in sizes:
            r = resume_check(n, 2)
            print(f"resume after SIGKILL at 50 %: {r['runs']:,} runs, {r['finished_before_kill']:,} finished before "
                  f"the kill, {r['lines']:,} ledger lines after the resume ({r['redone']} runs done twice), resume "
                  f"{r['resume_s']:.1f} s", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-map", action="store_true", help="do not run the full robustness-map campaign")
    ap.add_argument("--runs-duration", type=float, default=4.0, help="simulated seconds per run")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of all configurations (speed-ups: median)")
    ap.add_argument("--scale", help="comma-separated campaign sizes for the scale figures (e.g. 1000,10000)")
    ap.add_argument("--scale-executors", default="local,dask", help="executors of --scale (local,dask)")
    ap.add_argument("--resume-check", action="store_true", help="with --scale: kill at 50 %% and resume (local)")
    ap.add_argument("--scale-one", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--executor", default="local", help=argparse.SUPPRESS)
    ap.add_argument("--workers", type=int, default=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.scale_one:
        import json  # noqa: PLC0415

        print(json.dumps(scale_one(args.scale_one, args.executor, args.workers)))
        return
    if args.scale:
        if not args.skip_map:
            map_storage()
        scale_main([int(x) for x in args.scale.split(",")], args.scale_executors.split(","), args.resume_check)
        return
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
