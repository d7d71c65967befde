"""Exceptions of the ``fmus`` layer (variable tables, code generation, FMU build, lookup)."""

from __future__ import annotations


class FmuError(Exception):
    """Base of every error raised by :mod:`fmus`; the ``flexlink`` CLI prints it as one line."""


class VariableTableError(FmuError, ValueError):
    """A ``variables.toml`` (or ``units.toml``) is malformed; the message names model, variable and fix."""


class FmuBuildError(FmuError, RuntimeError):
    """Generating, compiling or packaging an FMU failed (missing tool, compiler error, ...)."""


class FmuNotFoundError(FmuError, LookupError):
    """No model or built FMU of that name; the message lists the available models."""
