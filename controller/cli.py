"""``flexlink design ...``: design a controller from specifications and print its analysis.

Examples
--------
``flexlink design foc`` (paper 1 (56) from phi_m = 70 deg, w_c = 20 rad/s), ``flexlink design ioc59
--json``, ``flexlink design dalpha --plot out/`` (paper 2 (70) and the quadratic-stability region),
``flexlink design inner-loop --inertia 1.85e-3 --viscous 28.5e-3``, ``flexlink design foc --realisation
oustaloup --band 0.1 3000 --order 9 --json`` (the discretisation errors and DC gains are in
``discretisation``), ``flexlink design inner-loop --dead-zone auto`` (the friction limit cycle of both
motors predicted by the describing function, the dead zone and gain scale of the remedy, the static
error bound: `controller.design.friction_cycle`).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from controller.errors import DesignError

logger = logging.getLogger(__name__)

PAPER1_NAMES = ("foc", "ioc57", "ioc58", "ioc59", "pd65")
PAPER2_NAMES = ("dalpha", "pd")
DESIGN_NAMES = PAPER1_NAMES + PAPER2_NAMES + ("inner-loop",)


def register(subparsers: Any) -> None:
    """Add the ``design`` sub-command to the ``flexlink`` parser."""
    p = subparsers.add_parser(
        "design", help="design a controller of paper 1 or 2 from specifications and analyse it",
        description="Design foc|ioc57|ioc58|ioc59|pd65 (paper 1 outer loop), dalpha|pd (paper 2 force control) "
                    "or inner-loop (motor PIDs) and print parameters, margins, sensitivity slope and "
                    "stability checks. Defaults are the papers' values.")
    p.add_argument("name", choices=DESIGN_NAMES, help="controller to design")
    p.add_argument("--phi-m", type=float, default=None, metavar="DEG",
                   help="phase margin [deg] (paper 1: 70, paper 2: 60)")
    p.add_argument("--wc", type=float, default=None, metavar="RAD_S",
                   help="gain crossover [rad/s] (paper 1: 20, paper 2: 30)")
    p.add_argument("--eps", type=float, default=1.0 / 60.0, help="inner-loop time constant [s] (1/60)")
    p.add_argument("--rho", type=float, default=0.01, help="controller filter time constant rho / mu [s] (0.01)")
    p.add_argument("--phi20", type=float, default=0.0, metavar="RAD", help="target attitude phi20* [rad] (0)")
    p.add_argument("--realisation", default="invfreqs",
                   choices=("invfreqs", "oustaloup", "refined-oustaloup", "paper-eq66"),
                   help="integer-order realisation of the FOC (invfreqs)")
    p.add_argument("--band", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="FOC: band of interest of the realisation [rad/s] (default 1 300, (66))")
    p.add_argument("--order", type=int, default=None, metavar="N",
                   help="FOC: order of the realisation of s^(alpha-1) (invfreqs 3, oustaloup 7, refined-oustaloup 9)")
    p.add_argument("--sample-time", type=float, default=None, metavar="TS",
                   help="sampling period of the discretisation / the remedy [s] (paper 1: 0.002)")
    p.add_argument("--w0", type=float, default=None, help="paper 2: link frequency [rad/s] (Table 1: 14.95)")
    p.add_argument("--alpha-decimals", type=int, default=None,
                   help="paper 2: round alpha before computing k_f (the paper used 1)")
    p.add_argument("--inertia", type=float, default=6.2e-3, help="inner loop: motor inertia J [kg m^2] (6.2e-3)")
    p.add_argument("--viscous", type=float, default=30.4e-3, help="inner loop: viscous friction v [N m s] (30.4e-3)")
    p.add_argument("--torque-gain", type=float, default=0.3, help="inner loop: n K_m [N m/V] (0.3)")
    p.add_argument("--pole", type=float, default=-60.0, help="inner loop: pole p [rad/s] (-60)")
    p.add_argument("--dead-zone", default=None, metavar="auto|off|RAD",
                   help="inner loop: friction remedy of paper 1 Sec. VI-G for both motors of Table I -- the "
                        "describing-function prediction of the friction limit cycle with and without it, the dead "
                        "zone and gain scale ('auto': designed) and the static error bound")
    p.add_argument("--gain-scale", type=float, default=None, help="inner loop with --dead-zone: fixed gain scale")
    p.add_argument("--law", default="foc", help="inner loop with --dead-zone: the 2-DOF law whose outer loop "
                                                "carries the gauge noise to the motors (foc)")
    p.add_argument("--noise-sigma", type=float, default=None, metavar="RAD",
                   help="inner loop with --dead-zone: gauge noise sigma the remedy is designed for (5e-4)")
    p.add_argument("--no-region", action="store_true", help="paper 2: skip the quadratic-stability region grid")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plot", type=Path, default=None, metavar="DIR", help="write Bode/Nyquist/sensitivity PNGs")
    p.set_defaults(handler=run_design)


def _clean(obj: Any) -> Any:
    """JSON-safe copy (numpy scalars, complex numbers, tuples)."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    return obj


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)) and value and all(isinstance(v, float) for v in value):
        return "[" + ", ".join(f"{v:.6g}" for v in value) + "]"
    return str(value)


def _print_tree(data: dict[str, Any], indent: int = 0) -> None:
    pad = "  " * indent
    for key, value in data.items():
        if isinstance(value, dict):
            print(f"{pad}{key}:")
            _print_tree(value, indent + 1)
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            print(f"{pad}{key}:")
            for item in value:
                print(f"{pad}  - " + ", ".join(f"{k}={_fmt(v)}" for k, v in item.items()))
        else:
            print(f"{pad}{key}: {_fmt(value)}")


def _plots_outer(design: Any, outdir: Path) -> list[str]:
    from controller.analysis.frequency import frequency_data, slow_loop
    from controller.analysis.plots import plot_bode, plot_nyquist, plot_sensitivities
    from controller.analysis.sensitivity import paper_band, sensitivities
    w = np.logspace(-1, 3.5, 3000)
    loops = [frequency_data(slow_loop(design.c_prime_ideal, design.w2, design.eps), w, "L (52), ideal"),
             frequency_data(slow_loop(design.c_prime, design.w2, design.eps), w, "L (52), realised"),
             frequency_data(slow_loop(design.c_prime_ideal, design.w2, 0.0), w, "L (50), ideal")]
    lo, hi = paper_band()
    ws = np.logspace(math.log10(lo), math.log10(hi), 2000)
    sens = [("ideal", sensitivities(design.c_prime_ideal, design.w2, ws)),
            ("realised", sensitivities(design.c_prime, design.w2, ws))]
    return [str(plot_bode(loops, outdir / f"{design.name}_bode.png", f"{design.name}: open loop")),
            str(plot_nyquist(loops, outdir / f"{design.name}_nyquist.png", f"{design.name}: Nyquist")),
            str(plot_sensitivities(sens, outdir / f"{design.name}_sensitivity.png", f"{design.name}: (60)-(61)"))]


def _plots_force(name: str, design: Any, region: Any, outdir: Path) -> list[str]:
    from controller.analysis.frequency import frequency_data
    from controller.analysis.plots import plot_bode, plot_nyquist, plot_region
    from controller.design.force import PAPER2_TABLE3
    w = np.logspace(-1, 3.5, 3000)
    eps = getattr(design, "eps", 1.0 / 60.0)
    data = []
    for K, v in [(0.0, 0.0)] + [(K, v) for _, K, v in PAPER2_TABLE3[::2]]:
        plant = design.robot.plant(K, v)
        data.append(frequency_data(lambda s, p=plant: design.c_prime_ideal(s) / (1 + eps * s) ** 2 * p(s), w,
                                   f"K={K:g}, v={v:g}"))
    files = [str(plot_bode(data, outdir / f"{name}_bode.png", f"{name}: C M G_p (paper 2 Fig. 10)")),
             str(plot_nyquist(data, outdir / f"{name}_nyquist.png", f"{name}: Nyquist"))]
    if region is not None:
        pts = [(0.0, 0.0)] + [(K, v) for _, K, v in PAPER2_TABLE3]
        files.append(str(plot_region(region.K_grid, region.v_grid, region.box_ok, pts, outdir / f"{name}_region.png")))
    return files


def _remedy_report(args: argparse.Namespace) -> dict[str, Any]:
    """``friction_remedy`` of ``flexlink design inner-loop --dead-zone ...`` (both motors of Table I)."""
    from controller.deployment import remedy_summary
    from controller.registry import remedy

    text = str(args.dead_zone).strip().lower()
    if text in ("auto", "off"):
        dz: Any = text
    else:
        try:
            dz = float(text)
        except ValueError:
            raise DesignError(f"--dead-zone {args.dead_zone!r}: give auto, off or a width in rad") from None
    kw: dict[str, Any] = {"dead_zone": dz, "p": args.pole}
    if args.gain_scale is not None:
        kw["gain_scale"] = args.gain_scale
    if args.noise_sigma is not None:
        kw["dead_zone_noise"] = args.noise_sigma
    designs = remedy(args.law, sample_time=0.002 if args.sample_time is None else args.sample_time, **kw)
    out = remedy_summary(designs)
    out["law"] = args.law
    out["note"] = ("limit cycle: describing function of the PID's integrator with the Coulomb-friction / "
                   "encoder-quantisation relay at the symmetric level g Q/2; worst_with_remedy: at the worst "
                   "level g Q; static_error_bound = dead_zone/g + Q [rad]")
    return out


def run_design(args: argparse.Namespace) -> int:
    """Handler of ``flexlink design``."""
    from controller.analysis.design_report import force_report, inner_report, outer_report
    from controller.design.force import design_dalpha, design_pd_equivalent
    from controller.design.inner_loop import design_inner_loop
    from controller.design.outer import design_outer

    name = args.name
    region = None
    design: Any = None
    if name in PAPER1_NAMES:
        from controller.design.outer import DEFAULT_BAND

        design = design_outer(name, phi_m_deg=70.0 if args.phi_m is None else args.phi_m,
                              w_c=20.0 if args.wc is None else args.wc, eps=args.eps, rho=args.rho,
                              phi20=args.phi20, realisation=args.realisation,
                              realisation_band=DEFAULT_BAND if args.band is None else tuple(args.band),
                              realisation_order=args.order)
        report = outer_report(design, sample_time=0.002 if args.sample_time is None else args.sample_time)
    elif name in PAPER2_NAMES:
        kw = dict(w_c0=30.0 if args.wc is None else args.wc, phi_m_deg=60.0 if args.phi_m is None else args.phi_m,
                  mu=args.rho, eps=args.eps, w0=args.w0)
        if name == "dalpha":
            design = design_dalpha(alpha_decimals=args.alpha_decimals, **kw)
        else:
            design = design_pd_equivalent(**kw)
        report, region = force_report(design, region=not args.no_region)
    else:
        if args.pole >= 0:
            raise DesignError(f"--pole {args.pole}: the inner-loop pole must be negative (e.g. --pole -60)")
        report = inner_report(design_inner_loop(args.inertia, args.viscous, args.torque_gain, args.pole))
        if args.dead_zone is not None:
            report["friction_remedy"] = _remedy_report(args)
    if args.plot is not None and design is not None:
        args.plot.mkdir(parents=True, exist_ok=True)
        files = (_plots_outer(design, args.plot) if name in PAPER1_NAMES
                 else _plots_force(name, design, region, args.plot))
        report["plots"] = files
    report = _clean(report)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print_tree(report)
    return 0
