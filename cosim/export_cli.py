"""The ``flexlink export`` sub-command: a system as an SSP archive or as one container FMU.

::

    flexlink export ssp flexlink2dof --out robot.ssp                  # controller signals as system connectors
    flexlink export ssp flexlink2dof --out robot-ol.ssp --open-loop --command q1=0.6 --command q2=-0.3
    flexlink export container my_system.toml --out robot.fmu --output phi1=plant.phi1

``SYSTEM`` is a built-in system name or a system TOML file (``docs/systems.md``).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from cosim.builtin import available_systems, builtin_system
from cosim.errors import CosimError
from cosim.system import System
from cosim.system_toml import load_system

logger = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``export`` sub-command (``export ssp`` and ``export container``)."""
    p = subparsers.add_parser(
        "export",
        help="write a system as an SSP archive (libcosim, ecos, fmpy.ssp) or as one container FMU",
        description="Export a built-in system or a system TOML file to another tool's format.",
    )
    sub = p.add_subparsers(dest="format", metavar="FORMAT")
    sub.required = True
    built_in = ", ".join(available_systems())

    ssp = sub.add_parser(
        "ssp",
        help="SSP 1.0 archive (SystemStructure.ssd + resources/*.fmu + resources/<system>.ssv)",
        description=(
            "Write an SSP 1.0 archive. By default the controller's measured signals and commands are the "
            "system's own connectors (fmpy.ssp and flexlink load it); --open-loop leaves them out so that "
            "tools without a controller (libcosim, ecos) run it, the commanded inputs holding their start "
            "values (--command)."
        ),
    )
    _common(ssp, built_in)
    ssp.add_argument("--open-loop", action="store_true",
                     help="leave the controller connectors and their links out (for libcosim and ecos)")
    ssp.add_argument("--command", action="append", default=[], metavar="SIGNAL=VALUE",
                     help="hold a controller command at VALUE (start value of the commanded input); repeatable")
    ssp.set_defaults(handler=export_ssp_command)

    cont = sub.add_parser(
        "container",
        help="one co-simulation FMU holding every FMU of the system (fmpy's container)",
        description=(
            "Write a container FMU: inputs = the controller commands, outputs = the measured signals (plus "
            "--output), parameters = the start values. It applies its inputs one step late "
            "(docs/systems.md, 'Other formats')."
        ),
    )
    _common(cont, built_in)
    cont.add_argument("--output", action="append", default=[], metavar="NAME=INSTANCE.VARIABLE",
                      help="expose one more inner output (e.g. phi1=plant.phi1); repeatable")
    cont.add_argument("--container-fmi", type=int, choices=[2, 3], default=2,
                      help="FMI version of the container itself (default 2)")
    cont.add_argument("--parallel", action="store_true", help="step the inner FMUs in parallel threads")
    cont.set_defaults(handler=export_container_command)


def _common(p: argparse.ArgumentParser, built_in: str) -> None:
    p.add_argument("system", help=f"built-in system name ({built_in}) or system TOML file")
    p.add_argument("--out", type=Path, required=True, help="file to write")
    p.add_argument("--fmi", type=int, choices=[2, 3], help="FMI version of the built-in FMUs (default 2)")


def load(spec: str, fmi: int | None) -> System:
    """A built-in system by name, or a system TOML file."""
    path = Path(spec)
    if path.suffix == ".toml" or path.exists():
        if fmi is not None:
            raise CosimError("--fmi applies to built-in systems only; set 'fmi' per FMU in the TOML file")
        return load_system(path, check=False)
    return builtin_system(spec, fmi=fmi)


def _pairs(items: list[str], what: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name or not value:
            raise CosimError(f"{what} {item!r}: write NAME=VALUE")
        out[name.strip()] = value.strip()
    return out


def export_ssp_command(args: argparse.Namespace) -> int:
    """Handler of ``flexlink export ssp``."""
    from cosim.ssp import export_ssp

    system = load(args.system, args.fmi)
    commands: dict[str, float] = {}
    for name, text in _pairs(args.command, "--command").items():
        try:
            commands[name] = float(text)
        except ValueError:
            raise CosimError(f"--command {name}={text}: the value must be a number (volts)") from None
    path = export_ssp(system, args.out, open_loop=args.open_loop, commands=commands)
    form = "open loop (no controller connectors)" if args.open_loop else "controller signals as system connectors"
    print(f"wrote {path}: system '{system.name}', {len(system.components)} FMUs, {form}")
    return 0


def export_container_command(args: argparse.Namespace) -> int:
    """Handler of ``flexlink export container``."""
    from cosim.container import export_container

    system = load(args.system, args.fmi)
    outputs = _pairs(args.output, "--output")
    path = export_container(system, args.out, outputs=outputs, fmi=args.container_fmi, parallel=args.parallel)
    print(f"wrote {path}: container FMU (FMI {args.container_fmi}.0) of system '{system.name}', "
          f"inputs {', '.join(system.commands) or 'none'}, outputs "
          f"{', '.join([*system.measured, *outputs]) or 'none'}")
    return 0


__all__ = ["register", "load", "export_ssp_command", "export_container_command"]
