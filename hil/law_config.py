"""Build a control law from command-line style settings (``--controller NAME --param k=v``).

The controller process of every link (`hil.lockstep`, `hil.can_controller`) builds its law here, so
``flexlink controller`` accepts exactly the names of `controller.registry.available` and the
keywords of `controller.registry.make_law`.
"""

from __future__ import annotations

import ast
import logging
from collections.abc import Iterable, Mapping
from typing import Any

from controller.errors import ControllerError
from controller.law import ControlLaw
from controller.registry import available, make_law

from hil.errors import ProtocolError

logger = logging.getLogger(__name__)


def parse_params(items: Iterable[str] | None) -> dict[str, Any]:
    """Parse ``["k=v", ...]``; values are Python literals (``0.5``, ``True``, ``None``, ``'tustin'``)
    or, when they are not, plain strings.

    Raises
    ------
    ProtocolError
        An item without ``=``.
    """
    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ProtocolError(f"--param {item!r}: write it as NAME=VALUE (e.g. --param phi_m_deg=60)")
        try:
            value: Any = ast.literal_eval(text.strip())
        except (ValueError, SyntaxError):
            value = text.strip()
        out[key.strip()] = value
    return out


def build_law(name: str, params: Mapping[str, Any] | None = None, robot: str | None = None,
              sample_time: float | None = None) -> ControlLaw:
    """`controller.registry.make_law` with a `ProtocolError` naming the choices on failure."""
    try:
        return make_law(name, robot=robot, sample_time=sample_time, **dict(params or {}))
    except ControllerError:
        raise
    except TypeError as exc:
        raise ProtocolError(f"control law {name!r}: {exc}; laws: {', '.join(available())}") from exc
