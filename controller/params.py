"""``KEY=VALUE`` settings of a control law from a command line (``--param realisation_band=[0.1,3000]``).

`parse_law_params` turns the strings into keyword overrides of `controller.registry.make_law`
(values are Python literals -- ``0.5``, ``[0.1, 3000]``, ``'auto'``, ``None`` -- or, when they are
not, plain strings such as ``auto``); `check_law_params` builds the law once so that a wrong key or
value is refused before a run starts, with the registry's message.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from typing import Any

from controller.errors import ControllerError

__all__ = ["check_law_params", "parse_law_params"]


def parse_law_params(items: Iterable[str] | None) -> dict[str, Any]:
    """Parse ``["key=value", ...]`` into ``make_law`` keywords.

    Parameters
    ----------
    items : iterable of str, optional
        Each ``NAME=VALUE``; a later item overrides an earlier one.

    Returns
    -------
    dict

    Raises
    ------
    ControllerError
        An item without ``=`` or without a name.
    """
    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, text = str(item).partition("=")
        if not sep or not key.strip():
            raise ControllerError(f"--param {item!r}: write it as NAME=VALUE (e.g. --param realisation_band=[0.1,3000])")
        text = text.strip()
        try:
            value: Any = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            value = text
        out[key.strip()] = value
    return out


def check_law_params(name: str, params: dict[str, Any], **kwargs: Any) -> None:
    """Build law ``name`` with ``params`` once (raises `ControllerError` with the registry's message)."""
    from controller.registry import make_law

    make_law(name, **kwargs, **params)
