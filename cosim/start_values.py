"""Start values from a system file, checked and converted to what the FMU's variable expects.

A start value is checked against the variable's type (`cosim.fmi_types`), its declared range
(``min`` / ``max`` of the variable or of its declared type) and, for an FMI 3 array, its shape:
arrays take a TOML list, nested or flat, in row-major order. Binary values are written as a hex
string (``"0a1bff"``, optionally ``"0x..."``); Enumeration values as the item's integer value or its
name (``"GREEN"``). Every refusal names ``instance.variable``, the value and what is expected.
"""

from __future__ import annotations

import math
from typing import Any

from cosim.errors import SystemDefinitionError
from cosim.fmi_types import TYPES
from cosim.fmu_file import VariableInfo

_FLOAT32_MAX = 3.4028234663852886e38


def flatten(value: Any) -> list[Any] | None:
    """The elements of a (nested) list in row-major order, None when ``value`` is not a list."""
    if not isinstance(value, (list, tuple)):
        return None
    out: list[Any] = []
    for item in value:
        inner = flatten(item)
        if inner is None:
            out.append(item)
        else:
            out.extend(inner)
    return out


def coerce_start(ref: str, v: VariableInfo, value: Any, shape: tuple[int, ...]) -> Any:
    """Check one start value and return it converted (a list for an array).

    Parameters
    ----------
    ref : str
        ``"instance.variable"`` for messages.
    v : VariableInfo
        The variable.
    value : object
        The value as written in the system (TOML / Python).
    shape : tuple of int
        The variable's shape (``()`` for a scalar), after structural parameters.

    Raises
    ------
    SystemDefinitionError
        Wrong type, out of range, wrong number of array elements.
    """
    if v.type not in TYPES or TYPES[v.type].kind == "clock":
        raise SystemDefinitionError(f"start value {ref!r}: variables of type {v.type} are not supported")
    if shape:
        size = math.prod(shape)
        items = flatten(value)
        if items is None:
            raise SystemDefinitionError(
                f"start value {ref!r} = {value!r}: the variable is an array of shape "
                f"{_shape_text(shape)}; give a list of {size} values (nested or flat, row-major)"
            )
        if len(items) != size:
            raise SystemDefinitionError(
                f"start value {ref!r}: expected {size} values for shape {_shape_text(shape)}, got {len(items)}"
            )
        return [_scalar(f"{ref}[{i + 1}]", v, x) for i, x in enumerate(items)]
    if flatten(value) is not None and v.type != "Binary":
        raise SystemDefinitionError(f"start value {ref!r} = {value!r}: the variable is a scalar {v.type}; give one value")
    return _scalar(ref, v, value)


def _shape_text(shape: tuple[int, ...]) -> str:
    return "[" + ", ".join(str(n) for n in shape) + "]"


def _scalar(ref: str, v: VariableInfo, value: Any) -> Any:
    kind = v.type
    t = TYPES[kind]
    if kind == "Enumeration":
        return _enumeration(ref, v, value)
    if t.kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SystemDefinitionError(f"start value {ref!r} = {value!r}: {kind} expects a number")
        x = float(value)
        if kind == "Float32" and math.isfinite(x) and abs(x) > _FLOAT32_MAX:
            raise SystemDefinitionError(f"start value {ref!r} = {value!r}: out of the Float32 range")
        _declared_range(ref, v, x)
        return x
    if t.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise SystemDefinitionError(
                f"start value {ref!r} = {value!r}: {kind} expects an integer (no decimal point)"
            )
        if not t.low <= value <= t.high:
            raise SystemDefinitionError(
                f"start value {ref!r} = {value}: out of the {kind} range [{t.low}, {t.high}]"
            )
        _declared_range(ref, v, value)
        return int(value)
    if kind == "Boolean":
        if not isinstance(value, bool):
            raise SystemDefinitionError(f"start value {ref!r} = {value!r}: Boolean expects true/false")
        return value
    if kind == "String":
        if not isinstance(value, str):
            raise SystemDefinitionError(f"start value {ref!r} = {value!r}: String expects a string")
        return value
    if kind == "Binary":
        return _binary(ref, value)
    raise SystemDefinitionError(f"start value {ref!r}: variables of type {kind} are not supported")


def _declared_range(ref: str, v: VariableInfo, x: float | int) -> None:
    low = v.min
    high = v.max
    if (low is not None and x < low) or (high is not None and x > high):
        lo = "-inf" if low is None else repr(low)
        hi = "inf" if high is None else repr(high)
        raise SystemDefinitionError(
            f"start value {ref!r} = {x!r}: out of the range the FMU declares [{lo}, {hi}]"
        )


def _enumeration(ref: str, v: VariableInfo, value: Any) -> int:
    items = dict(v.enum_items or ())
    if isinstance(value, str):
        if value not in items:
            known = ", ".join(f"{n} ({k})" for n, k in items.items()) or "none declared"
            raise SystemDefinitionError(
                f"start value {ref!r} = {value!r}: not an item of {v.declared_type or 'the enumeration'}; "
                f"items: {known}"
            )
        return items[value]
    if isinstance(value, bool) or not isinstance(value, int):
        raise SystemDefinitionError(
            f"start value {ref!r} = {value!r}: Enumeration expects an item name or its integer value"
        )
    if items and value not in items.values():
        known = ", ".join(f"{n} ({k})" for n, k in items.items())
        raise SystemDefinitionError(
            f"start value {ref!r} = {value}: not a value of {v.declared_type or 'the enumeration'}; items: {known}"
        )
    return int(value)


def _binary(ref: str, value: Any) -> bytes:
    if isinstance(value, (bytes, bytearray)):
        return bytes(value)
    if isinstance(value, str):
        text = value[2:] if value.lower().startswith("0x") else value
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    raise SystemDefinitionError(
        f"start value {ref!r} = {value!r}: Binary expects a hex string such as \"0a1bff\""
    )


__all__ = ["coerce_start", "flatten"]
