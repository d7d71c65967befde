"""``flexlink campaign run | list | report | repair | export``."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path
from typing import Any

from campaigns.library import builtin_description, builtin_names, load_campaign

logger = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``campaign`` with its sub-commands ``run``, ``list``, ``report``, ``repair`` and ``export``."""
    p = subparsers.add_parser("campaign", help="batch disturbance-robustness campaigns (docs/campaigns.md)",
                              description="Run, list and report batch campaigns (docs/campaigns.md).")
    sub = p.add_subparsers(dest="campaign_command", metavar="SUBCOMMAND")
    r = sub.add_parser("run", help="run (or resume) a campaign file or a built-in campaign",
                       description="Run a campaign into --out; running again into the same folder resumes it "
                                   "(finished runs are skipped).")
    r.add_argument("campaign", metavar="FILE|NAME", help="campaign TOML file or built-in name (see 'list')")
    r.add_argument("--out", required=True, metavar="DIR|URL",
                   help="results store: a folder (created; reused to resume) or an fsspec URL every worker reaches "
                        "(s3://bucket/name, file:///shared/name)")
    r.add_argument("--workers", type=int, help="local worker processes (default: all cores; 0: in this process)")
    r.add_argument("--scheduler", metavar="URL", help="Dask scheduler tcp://HOST:PORT instead of the local pool")
    r.add_argument("--reduced", action="store_true", help="the campaign's short [reduced] form (CI)")
    r.add_argument("--run-timeout", type=float, metavar="S",
                   help="wall-clock limit of each run [s] (default: the campaign's timeout_s, else 60 s + 10 x the "
                        "simulated duration); a run past it is recorded with status 'timeout'")
    r.add_argument("--retry-failed", action="store_true",
                   help="also run again the runs recorded 'failed' or 'timeout' (infrastructure failures always are)")
    r.add_argument("--max-runs", type=int, metavar="N",
                   help="accept a campaign of up to N runs (default limit: 100,000)")
    r.add_argument("--reconnect", type=float, default=60.0, metavar="S",
                   help="Dask: seconds to wait for a lost scheduler to come back before stopping (default 60)")
    r.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    r.add_argument("--report", action="store_true", help="write the HTML report when done")
    r.set_defaults(handler=run_command)
    ls = sub.add_parser("list", help="list the built-in campaigns")
    ls.add_argument("--json", action="store_true", help="JSON output")
    ls.set_defaults(handler=list_command)
    rep = sub.add_parser("report", help="write PNG plots and an HTML page for a results folder")
    rep.add_argument("results", metavar="RESULTS", help="results folder (or store URL) of 'campaign run'")
    rep.add_argument("--out", type=Path, help="report folder (default: RESULTS/report)")
    rep.set_defaults(handler=report_command)
    fix = sub.add_parser("repair", help="drop corrupt ledger lines of a results folder (their runs are redone)",
                         description="Drop corrupt or torn lines of RESULTS/rows.jsonl and rows whose series is "
                                     "missing; the next 'campaign run' redoes those runs. The dropped lines are kept "
                                     "in RESULTS/rows.dropped-*.jsonl.")
    fix.add_argument("results", metavar="RESULTS", help="results folder (or store URL) of 'campaign run'")
    fix.set_defaults(handler=repair_command)
    exp = sub.add_parser("export", help="every run's series in one Parquet, CSV or NetCDF file",
                         description="Write the stored series of every run of a results folder into one columnar "
                                     "file (long format: run_id, index, time, columns) for pandas / xarray.")
    exp.add_argument("results", metavar="RESULTS", help="results folder (or store URL) of 'campaign run'")
    exp.add_argument("--format", choices=("parquet", "csv", "netcdf"), default="parquet", help="file format")
    exp.add_argument("--out", type=Path, help="output file (default: RESULTS/series.parquet|csv|nc)")
    exp.set_defaults(handler=export_command)
    p.set_defaults(handler=lambda args: (p.print_help(sys.stderr), 2)[1])


class _Progress:
    """tqdm bar on a terminal, plain log lines (with ETA) otherwise."""

    def __init__(self, quiet: bool) -> None:
        self.bar: Any = None
        self.tty = sys.stderr.isatty() and not quiet
        self.t0 = time.monotonic()
        self.start = 0
        self.last_log = 0.0

    def __call__(self, done: int, total: int, row: dict[str, Any] | None) -> None:
        if row is None:
            self.start = done
            self.t0 = time.monotonic()
            if self.tty:
                from tqdm import tqdm  # noqa: PLC0415

                self.bar = tqdm(total=total, initial=done, unit="run", file=sys.stderr, dynamic_ncols=True)
            else:
                print(f"campaign: {total - done} of {total} runs to do", file=sys.stderr, flush=True)
            return
        if self.bar is not None:
            self.bar.update(1)
            if row.get("status") != "ok":
                self.bar.set_postfix_str(f"last: {row.get('status')}")
            return
        now = time.monotonic()
        if now - self.last_log < 2.0 and done < total:
            return
        self.last_log = now
        rate = (done - self.start) / max(now - self.t0, 1e-9)
        eta = (total - done) / rate if rate > 0 else float("nan")
        print(f"campaign: {done}/{total} runs done ({60 * rate:.1f} runs/min, ETA {eta:.0f} s)", file=sys.stderr,
              flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_command(args: argparse.Namespace) -> int:
    """``flexlink campaign run``."""
    from campaigns.errors import CampaignError  # noqa: PLC0415
    from campaigns.runner import make_executor, run_campaign  # noqa: PLC0415
    from campaigns.spec import run_limit  # noqa: PLC0415

    if args.max_runs is not None and args.max_runs < 1:
        raise CampaignError(f"--max-runs {args.max_runs}: use a positive number of runs")
    if args.run_timeout is not None and not args.run_timeout > 0:
        raise CampaignError(f"--run-timeout {args.run_timeout}: use a number of seconds > 0")
    if not args.reconnect >= 0 or args.reconnect == float("inf"):
        raise CampaignError(f"--reconnect {args.reconnect}: use a number of seconds >= 0 (0: stop at once)")
    with run_limit(args.max_runs):
        spec = load_campaign(args.campaign, reduced=args.reduced)
    executor = make_executor(args.workers, args.scheduler, spec.retries, args.reconnect)
    progress = _Progress(quiet=False)
    try:
        result = run_campaign(spec, args.out, executor=executor, progress=progress, retry_failed=args.retry_failed,
                              run_timeout=args.run_timeout)
    finally:
        progress.close()
    counts = dict(result.counts)
    runs = sum(counts.values())          # not len(result.rows): a 100,000-run campaign's rows stay on disk
    report = None
    if args.report:
        from campaigns.report import write_report  # noqa: PLC0415

        report = write_report(args.out)
    if args.json:
        print(json.dumps({"campaign": spec.name, "out": str(args.out), "runs": runs, "status": counts,
                          "skipped": result.skipped, "wall_s": result.wall_s,
                          "files": {k: str(v) for k, v in result.files.items()},
                          "report": str(report) if report else None}, indent=1))
    else:
        print(f"campaign {spec.name}: {runs} runs "
              f"({', '.join(f'{v} {k}' for k, v in sorted(counts.items()))}), "
              f"{result.skipped} resumed, {result.wall_s:.1f} s -> {args.out}")
        for key, path in result.files.items():
            print(f"  {key}: {path}")
        if "summary" in result.files:
            print(Path(result.files["summary"]).read_text(), end="")
        if report:
            print(f"  report: {report}")
    return 0 if not (counts.get("failed") or counts.get("timeout")) else 3


def list_command(args: argparse.Namespace) -> int:
    """``flexlink campaign list``."""
    names = builtin_names()
    if args.json:
        print(json.dumps({n: builtin_description(n) for n in names}, indent=1))
        return 0
    width = max(len(n) for n in names)
    for n in names:
        spec = load_campaign(n)
        print(f"{n:<{width}}  {spec.count():>4} runs  {builtin_description(n)}")
    return 0


def report_command(args: argparse.Namespace) -> int:
    """``flexlink campaign report``."""
    from campaigns.report import write_report  # noqa: PLC0415

    page = write_report(args.results, args.out)
    print(page)
    return 0


def repair_command(args: argparse.Namespace) -> int:
    """``flexlink campaign repair``."""
    from campaigns.store import ResultsStore  # noqa: PLC0415

    store = ResultsStore(args.results)
    report = store.repair()
    for line, reason in report["dropped"]:
        print(f"  dropped line {line}: {reason}")
    if report["dropped"]:
        print(f"{args.results}: dropped {len(report['dropped'])} line(s), kept {report['lines']} (backup: "
              f"{report['backup']}); run 'flexlink campaign run ... --out {args.results}' to redo those runs")
    else:
        print(f"{args.results}: {report['lines']} line(s), nothing to repair")
    return 0


def export_command(args: argparse.Namespace) -> int:
    """``flexlink campaign export``."""
    from campaigns.export import export_series  # noqa: PLC0415
    from campaigns.store import ResultsStore  # noqa: PLC0415

    print(export_series(ResultsStore(args.results), args.format, args.out))
    return 0
