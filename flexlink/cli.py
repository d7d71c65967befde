"""The ``flexlink`` command line.

Each layer contributes its sub-commands through a ``register(subparsers)`` function in its own
``cli`` module; this module only assembles them, sets up logging and maps our exceptions to a
clear one-line message and a non-zero exit status.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import logging
import re
import sys
from collections.abc import Sequence
from typing import NoReturn

from flexlink import __version__

logger = logging.getLogger(__name__)

#: Modules that provide sub-commands, in the order they appear in ``flexlink --help``.
COMMAND_MODULES: tuple[str, ...] = (
    "cosim.cli",
    "cosim.export_cli",
    "fmus.cli",
    "controller.cli",
    "hil.cli",
    "hil.conformance.cli",
    "campaigns.cli",
)


class SuggestingParser(argparse.ArgumentParser):
    """An ArgumentParser whose "invalid choice" errors add the closest valid choice."""

    def error(self, message: str) -> NoReturn:  # noqa: D102 (argparse API)
        match = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if match:
            choices = re.findall(r"'([^']*)'", match.group(2))
            close = difflib.get_close_matches(match.group(1), choices, n=1, cutoff=0.5)
            if close:
                message += f"; did you mean '{close[0]}'?"
        super().error(message)


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every available sub-command."""
    parser = SuggestingParser(
        prog="flexlink",
        description="Co-simulate, design and test controllers for lightweight flexible-link robots.",
    )
    parser.add_argument("--version", action="version", version=f"flexlink-cosim {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=SuggestingParser)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:  # a real missing dependency inside the module: say so
                raise
            continue
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``flexlink`` console script; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    if not getattr(args, "handler", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        status = args.handler(args)
    except KeyboardInterrupt:
        logger.error("interrupted")
        return 130
    except FlexlinkUserError as exc:
        logger.error("%s", exc)
        return 1
    return int(status or 0)


def _user_error_types() -> tuple[type[BaseException], ...]:
    """The exception bases of every layer: errors a user can fix, reported without a traceback."""
    types: list[type[BaseException]] = []
    for module_name, attr in (
        ("fmus.errors", "FmuError"),
        ("cosim.errors", "CosimError"),
        ("controller.errors", "ControllerError"),
        ("hil.errors", "LinkError"),
        ("campaigns.errors", "CampaignError"),
    ):
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError:
            continue
        types.append(getattr(module, attr))
    return tuple(types) or (RuntimeError,)


FlexlinkUserError = _user_error_types()

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
