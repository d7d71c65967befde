"""``flexlink fmus ...``: build the FMUs and list them.

``flexlink fmus build --out DIR [--fmi 2|3|both] [--source] [--model NAME ...]`` writes
``DIR/fmi{2,3}/<Name>.fmu`` (source FMUs: ``DIR/source/fmi{2,3}/<Name>.fmu``) and prints the paths.
``flexlink fmus list`` prints each model, its FMI versions and the path of each built FMU.
"""

from __future__ import annotations

import argparse
from pathlib import Path

_FMI_CHOICES = {"2": (2,), "3": (3,), "both": (2, 3)}


def _build(args: argparse.Namespace) -> int:
    from fmus.build import build_all

    paths = build_all(Path(args.out), fmi_versions=_FMI_CHOICES[args.fmi], source=args.source,
                      models=args.model or None)
    for p in paths:
        print(p)
    return 0


def _list(args: argparse.Namespace) -> int:
    from fmus import fmu_cache
    from fmus.build import model_folders

    available = set(fmu_cache.available())
    for name in sorted(model_folders()):
        if name not in available:
            print(f"{name}\t(no model.c yet: not buildable)")
            continue
        for fmi in (2, 3):
            location = fmu_cache.locate(name, fmi, build=args.build)
            print(f"{name}\tFMI {fmi}\t{location or '(not built yet: use --build or fmus.path())'}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``fmus`` command group to the ``flexlink`` parser."""
    fmus_parser = subparsers.add_parser("fmus", help="build and list the FMUs",
                                        description="Build the FMUs (FMI 2.0 / 3.0 co-simulation) and list them.")
    commands = fmus_parser.add_subparsers(dest="fmus_command", metavar="SUBCOMMAND")

    build = commands.add_parser("build", help="build FMUs into a folder",
                                description="Build binary or source FMUs into DIR/[source/]fmi{2,3}/<Name>.fmu.")
    build.add_argument("--out", required=True, metavar="DIR", help="output folder")
    build.add_argument("--fmi", choices=sorted(_FMI_CHOICES), default="both", help="FMI version (default: both)")
    build.add_argument("--source", action="store_true",
                       help="source FMUs (sources + buildDescription, no binaries) for `fmpy compile`")
    build.add_argument("--model", action="append", metavar="NAME",
                       help="build only this model (repeatable; default: all models with a model.c)")
    build.set_defaults(handler=_build)

    listing = commands.add_parser("list", help="list the models and their built FMUs")
    listing.add_argument("--build", action="store_true", help="build missing FMUs (into the cache) first")
    listing.set_defaults(handler=_list)
