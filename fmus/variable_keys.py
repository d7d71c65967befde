"""Parsing of the variable-table keys beyond the scalar basics: ``enum`` (Int32 documentation
and Enumeration items), ``dimensions`` and array ``start`` lists, and the model-exchange keys
``derivative``, ``event_indicator``, ``nominal``, ``reinit`` (one row at a time; the rules between
rows are in :mod:`fmus.table_checks`). Used by :mod:`fmus.variable_table`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any

from fmus.errors import VariableTableError
from fmus.fmi_types import TYPES as FMI_TYPES, check_value

_PART = r"[A-Za-z_][A-Za-z0-9_]*"
_STRUCTURED = rf"{_PART}(\.{_PART})*"
#: Variable names: structured identifiers (``motor.J``) or ``der(<name>)``.
NAME_RE = re.compile(rf"^({_STRUCTURED}|der\({_STRUCTURED}\))$")


class ErrorContext:
    """What the parsers need from the table context: ``error(message, variable)``."""

    error: Callable[..., VariableTableError]


def is_number(x: Any) -> bool:
    """True for int and float values (not bool)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def check_typed(ctx: ErrorContext, name: str, type_: str, key: str, value: Any) -> Any:
    """Type-check one value (start/min/max element) of a variable and return it normalised."""
    try:
        return check_value(FMI_TYPES[type_], value)
    except ValueError as exc:
        raise ctx.error(f"{key} {exc}", name) from None


def flatten(value: Any) -> list[Any] | None:
    """A nested list flattened row-major; ``None`` if the nesting is ragged."""
    if not isinstance(value, list):
        return [value]
    if not value:
        return []
    nested = [isinstance(x, list) for x in value]
    if any(nested) != all(nested):
        return None
    parts = [flatten(x) for x in value]
    if any(p is None for p in parts) or len({len(p) for p in parts if p is not None}) > 1 and all(nested):
        return None
    return [x for p in parts if p is not None for x in p]


def parse_enum(ctx: ErrorContext, raw: dict[str, Any], name: str, type_: str) -> tuple[tuple[int, str], ...] | None:
    """The sorted ``(value, label)`` items of ``enum`` (required for Enumeration), or ``None``."""
    if "enum" not in raw:
        if type_ == "Enumeration":
            raise ctx.error('an Enumeration needs its items: add enum = {1 = "red", 2 = "green"}', name)
        return None
    if type_ not in ("Int32", "Enumeration"):
        raise ctx.error(f"enum given for a {type_} variable: enums are for Int32 and Enumeration only", name)
    table = raw["enum"]
    if not isinstance(table, dict) or not table:
        raise ctx.error('enum must be a non-empty table like {0 = "none", 1 = "white"}', name)
    items = []
    for key, label in table.items():
        try:
            value = int(key)
        except ValueError:
            raise ctx.error(f"enum key {key!r} is not an integer", name) from None
        if not isinstance(label, str) or not label:
            raise ctx.error(f"enum label of {value} must be a non-empty string", name)
        check_typed(ctx, name, type_, f"enum key {key}", value)
        items.append((value, label))
    if len({label for _, label in items}) != len(items):
        raise ctx.error("enum labels must be unique", name)
    return tuple(sorted(items))


def parse_dimensions(ctx: ErrorContext, raw: dict[str, Any], name: str, type_: str) -> tuple[int | str, ...] | None:
    """``dimensions``: sizes (int >= 1) and structural-parameter names, or ``None`` for scalars."""
    if "dimensions" not in raw:
        return None
    dims = raw["dimensions"]
    if FMI_TYPES[type_].kind in ("string", "binary"):
        raise ctx.error(f"arrays of {type_} are not supported: use numeric or Boolean arrays", name)
    if not isinstance(dims, list) or not dims:
        raise ctx.error('dimensions must be a non-empty list like [3] or [2, "n"]', name)
    for d in dims:
        ok = (isinstance(d, int) and not isinstance(d, bool) and d >= 1) or (isinstance(d, str) and d)
        if not ok:
            raise ctx.error(f"dimension {d!r}: use a size >= 1 or the name of a structural parameter", name)
    return tuple(dims)


def parse_model_exchange_keys(ctx: ErrorContext, raw: dict[str, Any], name: str, type_: str, causality: str,
                               variability: str) -> dict[str, Any]:
    """``derivative``, ``event_indicator``, ``nominal`` and ``reinit`` of one row."""
    extra: dict[str, Any] = {}
    if "derivative" in raw:
        state = raw["derivative"]
        if type_ != "Float64" or variability != "continuous" or causality not in ("local", "output"):
            raise ctx.error("derivative is for continuous Float64 locals or outputs (the state derivatives)", name)
        if not isinstance(state, str) or not NAME_RE.match(state):
            raise ctx.error(f"derivative = {state!r}: name the state variable, e.g. derivative = \"x\"", name)
        if "start" in raw:
            raise ctx.error("a state derivative is calculated by the model: remove its start", name)
        extra["derivative"] = state
    event_indicator = raw.get("event_indicator", False)
    if not isinstance(event_indicator, bool):
        raise ctx.error("event_indicator must be true or false", name)
    if event_indicator and (type_ != "Float64" or causality != "local" or variability != "continuous"):
        raise ctx.error("event_indicator = true needs a continuous Float64 local variable", name)
    extra["event_indicator"] = event_indicator
    if "nominal" in raw:
        nominal = raw["nominal"]
        if FMI_TYPES[type_].kind != "float" or not is_number(nominal) or not (
                math.isfinite(nominal) and nominal > 0):
            raise ctx.error(f"nominal = {nominal!r}: give a finite number > 0 (Float64/Float32 only)", name)
        extra["nominal"] = float(nominal)
    reinit = raw.get("reinit", False)
    if not isinstance(reinit, bool):
        raise ctx.error("reinit must be true or false", name)
    extra["reinit"] = reinit
    return extra
