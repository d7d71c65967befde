"""``flexlink run``: run the default scenario or a system file into a fresh run folder."""

from __future__ import annotations

import argparse
import datetime as _dt
import functools
import json
import logging
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from cosim.builtin import available_systems, builtin_system
from cosim.errors import CosimError, NonFiniteOutput, RunTimeout, StepError
from cosim.fmu_system import single_fmu_system
from cosim.isolation import run_isolated
from cosim.port import ControllerPort
from cosim.loops import LoopError
from cosim.master import Master
from cosim.plots import plot_run
from cosim.recording import RunResult, atomic_write
from cosim.scenario import DEFAULT_DURATION, default_system, law_settings, make_port
from cosim.system import System
from cosim.system_toml import load_system

logger = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``run`` sub-command."""
    p = subparsers.add_parser(
        "run",
        help="run the default scenario (2-DOF robot, paper 1 Fig. 9 disturbance) or a system file",
        description=(
            "Run a co-simulation into a fresh run folder (results.npz, run.json, summary.json, "
            "plot.png). Without SYSTEM: the built-in 2-DOF robot with the paper 1 Fig. 9 "
            "disturbance on the azimuth strain gauge and the best controller available. SYSTEM is "
            "a system TOML file (docs/systems.md), an SSP file (.ssp / .ssd), a built-in name "
            f"({', '.join(available_systems())}) or one .fmu file (run open-loop, every output recorded)."
        ),
    )
    p.add_argument("system", nargs="?", help="system TOML file, .ssp/.ssd file, built-in system name or .fmu file")
    p.add_argument("--out", type=Path, help="run folder (default: runs/<timestamp>-<name>/)")
    p.add_argument("--duration", type=float, help="run length [s] (default: the system's stop_time)")
    p.add_argument("--controller", help="control law name (controller registry, e.g. foc, pd65, dalpha) or 'pd-test'")
    p.add_argument("--param", action="append", metavar="KEY=VALUE", default=[],
                   help="a setting of the control law (make_law keyword; repeatable), e.g. --param dead_zone=auto "
                        "--param realisation_band=[0.1,3000]; over the system's [controller] params")
    p.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"], help="override the master algorithm")
    p.add_argument("--fmi", type=int, choices=[2, 3], help="FMI version of the built-in FMUs")
    p.add_argument("--no-plot", action="store_true", help="do not draw plot.png")
    p.add_argument("--isolate", action="store_true",
                   help="host the FMUs (and the controller) in a child process: a crashing FMU becomes an error "
                        "naming it, with the results up to the crash saved; --timeout then also stops an FMU "
                        "stuck inside a call")
    p.add_argument("--timeout", type=float, metavar="S",
                   help="stop the run after S seconds of wall-clock time, results so far saved (checked between "
                        "steps; with --isolate also an FMU stuck inside a call)")
    fmu = p.add_argument_group("when SYSTEM is a .fmu file")
    fmu.add_argument("--interface", choices=["co-simulation", "model-exchange"],
                     help="interface to run (default: co-simulation when the FMU has both)")
    fmu.add_argument("--solver", choices=["cvode", "euler"],
                     help="model exchange: integrator (default cvode; implies --interface model-exchange)")
    fmu.add_argument("--rtol", type=float, help="model exchange, cvode: relative tolerance (default 1e-6)")
    fmu.add_argument("--step-size", type=float,
                     help="communication step [s] (default: the FMU's DefaultExperiment stepSize)")
    p.add_argument("--json", action="store_true", help="print the run summary as JSON on stdout")
    p.set_defaults(handler=run_command)


def _fresh_folder(base: Path | None, name: str) -> Path:
    """A new, empty, writable run folder (created here, so that a bad --out fails before the run)."""
    if base is not None:
        if base.exists() and not base.is_dir():
            raise CosimError(f"--out {base} is a file; give a folder for the run's results")
        if base.exists() and any(base.iterdir()):
            raise CosimError(f"run folder {base} exists and is not empty; choose a fresh --out")
        folder = base
    else:
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        folder = Path("runs") / f"{stamp}-{name}"
        i = 1
        while folder.exists():
            i += 1
            folder = Path("runs") / f"{stamp}-{name}-{i}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise CosimError(f"cannot write the run folder {folder}: {exc.strerror or exc}; choose another --out") from exc
    return folder


def _duration(value: float | None) -> None:
    if value is not None and not (math.isfinite(value) and value > 0.0):
        raise CosimError(f"--duration {value} must be a finite number of seconds > 0")


def _load(args: argparse.Namespace) -> tuple[System, str]:
    if args.system is None:
        return default_system(fmi=args.fmi), "default scenario (paper 1 Fig. 9 on sg1)"
    path = Path(args.system)
    fmu_only = ("interface", "solver", "rtol", "step_size")
    given = [f"--{k.replace('_', '-')}" for k in fmu_only if getattr(args, k, None) is not None]
    if path.suffix == ".fmu":
        if args.fmi is not None:
            raise CosimError("--fmi applies to built-in systems only")
        options = {k: getattr(args, k) for k in ("interface", "solver", "rtol") if getattr(args, k) is not None}
        if "interface" not in options and ("solver" in options or "rtol" in options):
            options["interface"] = "model-exchange"  # a solver only makes sense for model exchange
        system = single_fmu_system(path, step_size=args.step_size, **options)
        return system, f"FMU {path}"
    if given:
        raise CosimError(f"{', '.join(given)} appl{'ies' if len(given) == 1 else 'y'} when SYSTEM is a .fmu "
                         "file; in a system file set these per FMU (docs/systems.md)")
    if path.suffix in (".ssp", ".ssd"):
        from cosim.ssp import load_ssp  # noqa: PLC0415

        if args.fmi is not None:
            raise CosimError("--fmi applies to built-in systems only")
        return load_ssp(path), f"SSP {path}"
    if path.suffix == ".toml" or path.exists():
        system = load_system(path, check=False)
        if args.fmi is not None:
            raise CosimError("--fmi applies to built-in systems only; set 'fmi' per FMU in the TOML file")
        return system, str(path)
    return builtin_system(args.system, fmi=args.fmi), f"built-in system {args.system}"


class _Progress:
    """tqdm bar on a terminal, a line every 10 % otherwise (stderr)."""

    def __init__(self, total_s: float, quiet: bool) -> None:
        self.bar = None
        self.last = -1
        self.quiet = quiet
        self.total_s = total_s
        if sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=round(total_s, 6), unit="s sim", file=sys.stderr, leave=False,
                            bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}]")

    def __call__(self, k: int, n: int) -> None:
        if self.bar is not None:
            self.bar.n = round(self.total_s * k / max(n, 1), 6)
            self.bar.refresh()
            return
        decile = (10 * k) // max(n, 1)
        if decile > self.last and not self.quiet:
            self.last = decile
            print(f"  {10 * decile:3d} %  t = {self.total_s * k / max(n, 1):.2f} s", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def summarize(result: RunResult, folder: Path) -> dict[str, Any]:
    """Key metrics of a run (also written to ``summary.json``)."""
    meta = result.metadata
    metrics: dict[str, Any] = {}
    for c in result.columns:
        x = result[c]
        if not len(x):
            continue
        if c.startswith("port."):
            metrics[f"{c}.max_abs"] = float(np.max(np.abs(x)))
            metrics[f"{c}.rms"] = float(math.sqrt(np.mean(x * x)))
        elif c.split(".", 1)[1] in ("phi1", "phi2", "theta_l", "theta1", "theta2", "theta_m", "F_contact"):
            metrics[f"{c}.final"] = float(x[-1])
    t = result.time
    for c in ("plant.phi1", "plant.phi2"):
        # drift of the tip while the Fig. 9 offset grows (4 s .. end): what the FOC must reject
        if c in result.columns and len(t) and t[-1] > 4.0:
            i4 = int(np.searchsorted(t, 4.0))
            metrics[f"{c}.drift_after_4s"] = float(result[c][-1] - result[c][i4])

    # Tip error against the law's reference (a registry law on the 2-DOF robot follows the registry's
    # default trajectory): the largest |phi - phi*| while a strain-gauge ramp drifts (paper 1 Fig. 9:
    # 4 s .. 10 s; the ramp is read from the gauges' start values) and the residual vibration over
    # the final 2 s (half the peak-to-peak of the error minus its straight-line fit, as
    # campaigns.metrics does), per axis and the larger of the two.
    law_name = str(meta.get("controller_name") or "")
    if law_name.startswith("controller.registry:") and {"plant.phi1", "plant.phi2"} <= set(result.columns) \
            and len(t) > 10:
        try:
            from controller.registry import LAWS_2DOF, default_trajectory  # noqa: PLC0415 (optional layer)
        except ImportError:
            LAWS_2DOF = ()
        if law_name.split(":", 1)[1] in LAWS_2DOF:
            ref = default_trajectory("2dof").evaluate(t)[:, 0, :]
            err = np.column_stack([result["plant.phi1"] - ref[:, 0], result["plant.phi2"] - ref[:, 1]])
            ramps = []
            for inst in ("sg1", "sg2"):
                st = (meta.get("fmus", {}).get(inst, {}) or {}).get("start_values", {}) or {}
                if st.get("ramp_enabled"):
                    ramps.append((float(st.get("ramp_start", 0.0)),
                                  float(st.get("ramp_start", 0.0)) + float(st.get("ramp_duration", 0.0))))
            if ramps:
                a, b = min(r[0] for r in ramps), max(r[1] for r in ramps)
                m = (t >= a - 1e-9) & (t <= b + 1e-9)
                if np.any(m):
                    per_axis = [float(np.max(np.abs(err[m, i]))) for i in range(2)]
                    metrics["tip_error_over_ramp_phi1_rad"], metrics["tip_error_over_ramp_phi2_rad"] = per_axis
                    metrics["tip_error_over_ramp_rad"] = max(per_axis)
                    metrics["ramp_interval_s"] = [a, b]
            w = t >= t[-1] - 2.0 - 1e-9
            vib = []
            for i in range(2):
                tt, ee = t[w] - t[w][0], err[w, i]
                r = ee - np.polyval(np.polyfit(tt, ee, 1), tt)
                vib.append(float(0.5 * (np.max(r) - np.min(r))))
            metrics["residual_vibration_phi1_rad"], metrics["residual_vibration_phi2_rad"] = vib
            metrics["residual_vibration_rad"] = max(vib)
    return {
        "folder": str(folder),
        "system": meta.get("system"),
        "controller": meta.get("controller_name"),
        "complete": result.complete,
        "failure": meta.get("failure"),
        "termination": result.termination,
        "simulated_s": float(t[-1] - t[0]) if len(t) else 0.0,
        "steps": meta.get("steps_done"),
        "algorithm": meta.get("master", {}).get("algorithm"),
        "step_size": meta.get("master", {}).get("step_size"),
        "timing": {
            "wall_s": meta.get("wall_time_s"),
            "us_per_step": meta.get("us_per_step"),
            "real_time_factor": meta.get("real_time_factor"),
        },
        "metrics": metrics,
    }


def _port_of(controller: str | None, params: dict[str, Any], system: System) -> ControllerPort | None:
    """The controller port of ``system`` (built in the child of an isolated run)."""
    return make_port(system, controller, params)[0]


def _law_params(items: list[str]) -> dict[str, Any]:
    """``--param KEY=VALUE`` items as law keywords (`controller.params.parse_law_params`)."""
    if not items:
        return {}
    try:
        from controller.errors import ControllerError  # noqa: PLC0415 (optional layer)
        from controller.params import parse_law_params  # noqa: PLC0415
    except ImportError as exc:
        raise CosimError(f"--param needs the controller package ({exc}); install flexlink-cosim whole") from None
    try:
        return parse_law_params(items)
    except ControllerError as exc:
        raise CosimError(str(exc)) from None


def _pair(metrics: dict[str, Any], key: str) -> str:
    return f"phi1 {metrics[key + '_phi1_rad']:.3g} rad, phi2 {metrics[key + '_phi2_rad']:.3g} rad"


def run_command(args: argparse.Namespace) -> int:
    """Handler of ``flexlink run``."""
    _duration(args.duration)
    if args.timeout is not None and not (math.isfinite(args.timeout) and args.timeout > 0):
        raise CosimError(f"--timeout {args.timeout} must be a finite number of seconds > 0")
    system, what = _load(args)
    if args.algorithm:
        system.settings.algorithm = args.algorithm
    if args.duration is not None and args.duration > system.settings.stop_time - system.settings.start_time:
        system.settings.stop_time = system.settings.start_time + args.duration
    elif args.system is None and args.duration is None:
        system.settings.stop_time = DEFAULT_DURATION
    params = _law_params(args.param)
    checked = system.check()
    port, controller = make_port(system, args.controller, params)
    folder = _fresh_folder(args.out, system.name)
    duration = args.duration if args.duration is not None else system.settings.stop_time - system.settings.start_time
    if not args.json:
        print(f"running {what} with {controller} for {duration:g} s into {folder}", file=sys.stderr)
    progress = _Progress(duration, quiet=args.json)
    failure: StepError | LoopError | RunTimeout | NonFiniteOutput | None = None
    meta = {"controller_name": controller, "scenario": what,
            "controller_params": law_settings(system, args.controller, params) if port is not None else {}}
    try:
        if args.isolate:
            if port is not None:
                port.close()  # the child builds its own
                port = None
            result = run_isolated(system, functools.partial(_port_of, args.controller, params), duration=duration,
                                  out_dir=folder, timeout=args.timeout, metadata=meta, progress=progress)
        else:
            with Master(checked) as master:
                result = master.run(port, duration=duration, out_dir=folder, progress=progress, metadata=meta,
                                    timeout=args.timeout)
    except (StepError, LoopError, RunTimeout, NonFiniteOutput) as exc:
        failure = exc
        result = exc.result
    except CosimError:
        if not any(folder.iterdir()):  # refused before anything ran: leave no empty folder behind
            folder.rmdir()
        raise
    finally:
        progress.close()
        if port is not None:
            port.close()
    if not args.no_plot and result is not None and len(result.time):
        plot_run(result, folder / "plot.png")
    summary = summarize(result, folder)
    atomic_write(folder / "summary.json", lambda f: f.write(json.dumps(summary, indent=2, default=str)), binary=False)
    if result is not None and result.termination is not None:
        term = result.termination
        print(f"stopped at t = {term['time']:.6g} s: FMU instance '{term['instance']}' asked to end the "
              f"simulation ({term['reason']}); results up to there are in {folder}", file=sys.stderr)
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        timing = summary["timing"]
        speed = (f", {timing['us_per_step']:.1f} us/step, {timing['real_time_factor']:.1f}x real time"
                 if timing["us_per_step"] is not None and timing["real_time_factor"] is not None else "")
        steps = summary["steps"] if summary["steps"] is not None else len(result.time) - 1
        print(f"{'stopped early' if failure else 'done'}: {steps} steps{speed}; results in {folder}")
        metrics = summary["metrics"]
        if "tip_error_over_ramp_rad" in metrics and "residual_vibration_rad" in metrics:
            print(f"tip error over the ramp {_pair(metrics, 'tip_error_over_ramp')}; residual vibration "
                  f"(last 2 s) {_pair(metrics, 'residual_vibration')}")
    if failure is not None:
        raise failure
    return 0
