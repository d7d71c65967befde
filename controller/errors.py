"""Exceptions of the ``controller`` layer.

Every exception raised on purpose by ``controller`` derives from `ControllerError`, so the
``flexlink`` command prints it as one clean line. Each also inherits the built-in exception that
fits (``ValueError`` for a specification that cannot be met, ``RuntimeError`` for a failure while
running), so callers that do not know this package can still catch it.
"""

from __future__ import annotations


class ControllerError(Exception):
    """Base of every error raised on purpose by the ``controller`` package."""


class DesignError(ControllerError, ValueError):
    """A controller cannot be designed from the given specifications (the message names the fix)."""


class NoPDEquivalentError(DesignError):
    """No PD controller (42) meets the specifications met by the D^alpha controller (paper 2, (54)-(55))."""


class RealisationError(ControllerError, ValueError):
    """An integer-order realisation or a discretisation of a controller cannot be built as asked."""


class AnalysisError(ControllerError, ValueError):
    """An analysis (margins, sensitivity, stability) cannot be carried out on the given data."""


class TrajectoryError(ControllerError, ValueError):
    """A reference trajectory violates a constraint of the control scheme (e.g. paper 1, Remark 1)."""


class ControlLawError(ControllerError, RuntimeError):
    """A real-time control law is misconfigured or was driven outside its valid range."""
