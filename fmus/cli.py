"""``flexlink fmus ...``: build the FMUs and list them.

``flexlink fmus build --out DIR [--fmi 2|3|both] [--source] [--model NAME ...]`` writes
``DIR/fmi{2,3}/<Name>.fmu`` (source FMUs: ``DIR/source/fmi{2,3}/<Name>.fmu``) and prints the paths.
``flexlink fmus list`` prints each model, its FMI versions and the FMU that ``fmus.path()`` (and so
the master) uses: the installed one or the per-user cache; ``flexlink fmus list --dir DIR`` lists
the FMUs a ``flexlink fmus build --out DIR`` wrote.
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

    if args.dir is not None:
        folder = Path(args.dir)
        found = sorted(folder.glob("fmi[23]/*.fmu")) + sorted(folder.glob("source/fmi[23]/*.fmu"))
        if not found:
            from fmus.errors import FmuNotFoundError

            raise FmuNotFoundError(f"no FMUs in {folder} (expected {folder}/fmi2/<Name>.fmu ...: build them with "
                                   f"`flexlink fmus build --out {folder}`)")
        for path in found:
            kind = "source" if "source" in path.parts[-3:] else "binary"
            print(f"{path.stem}	FMI {path.parent.name[-1]}	{kind}	{path}")
        return 0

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
                       help="write source FMUs (sources + buildDescription, no binaries) for `fmpy compile`, "
                            "instead of binary FMUs")
    build.add_argument("--model", action="append", metavar="NAME",
                       help="build only this model (repeatable; default: all models with a model.c)")
    build.set_defaults(handler=_build)

    listing = commands.add_parser("list", help="list the models and the FMUs the master uses",
                                  description="List each model and the FMU fmus.path() resolves to (installed or "
                                              "cached); with --dir, the FMUs that `fmus build --out DIR` wrote.")
    listing.add_argument("--build", action="store_true", help="build missing FMUs (into the cache) first")
    listing.add_argument("--dir", metavar="DIR", help="list the FMUs built into DIR instead")
    listing.set_defaults(handler=_list)
