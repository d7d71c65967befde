"""The ``<ModelVariables>`` and ``<TypeDefinitions>`` elements of ``modelDescription.xml``.

One function per FMI version turns a :class:`fmus.variable_table.Variable` into its XML lines:
FMI 2.0 ``<ScalarVariable>`` with a ``<Real|Integer|Boolean|String|Enumeration>`` child, FMI 3.0
typed elements (``<Float64>``, ``<UInt64>``, ``<Binary>``, ...) with ``<Dimension>`` children
for arrays. Pure text generation (see :mod:`fmus.model_description`).
"""

from __future__ import annotations

from collections.abc import Sequence
from xml.sax.saxutils import quoteattr

from fmus.variable_table import ModelTable, Variable


def attrs(pairs: Sequence[tuple[str, object]]) -> str:
    """``key="value"`` pairs, skipping ``None`` values; booleans as ``true``/``false``."""
    parts = []
    for key, value in pairs:
        if value is None:
            continue
        if isinstance(value, bool):
            value = "true" if value else "false"
        parts.append(f"{key}={quoteattr(str(value))}")
    return " ".join(parts)


def _number(value: float | int | bool, kind: str) -> str:
    if kind == "bool":
        return "true" if value else "false"
    if kind == "float":
        return repr(float(value))
    return str(int(value))


def _start_text(v: Variable) -> str:
    kind = v.fmi_type.kind
    if isinstance(v.start, tuple):
        return " ".join(_number(x, kind) for x in v.start)
    if kind in ("string", "binary"):
        return str(v.start)
    return _number(v.start, kind)


def _description(v: Variable) -> str | None:
    text = v.description
    bounded = v.enum is not None or v.min is not None or v.max is not None
    if bounded:
        suffix = f"[allowed: {v.range_text()}]"
        text = f"{text} {suffix}" if text else suffix
    return text or None


def has_start_in_xml(table: ModelTable, v: Variable) -> bool:
    """Parameters and inputs publish their start; outputs and locals only when they are
    continuous states with a start (``initial = "exact"``); other outputs are calculated."""
    if v.start is None:
        return False
    return v.causality in ("parameter", "structuralParameter", "input") or v.name in table.state_names()


def _initial(table: ModelTable, v: Variable) -> str | None:
    if v.causality in ("output", "local") and has_start_in_xml(table, v):
        return "exact"
    return None


def _bounds(v: Variable) -> list[tuple[str, object]]:
    kind = v.fmi_type.kind
    if kind not in ("float", "int"):
        return []
    return [("min", None if v.min is None else _number(v.min, kind)),
            ("max", None if v.max is None else _number(v.max, kind))]


def fmi2_variable(table: ModelTable, v: Variable, index: dict[str, int]) -> list[str]:
    """``<ScalarVariable>`` lines of ``v`` (``index``: 1-based ScalarVariable index by name)."""
    head = attrs([("name", v.name), ("valueReference", v.vr), ("description", _description(v)),
                  ("causality", v.causality), ("variability", v.variability), ("initial", _initial(table, v))])
    element = v.fmi_type.fmi2
    pairs: list[tuple[str, object]] = []
    if v.type == "Enumeration":
        pairs.append(("declaredType", v.declared_type))
    if v.unit:
        pairs.append(("unit", v.unit))
    pairs += _bounds(v)
    if v.nominal is not None:
        pairs.append(("nominal", repr(v.nominal)))
    if has_start_in_xml(table, v):
        pairs.append(("start", _start_text(v)))
    if v.derivative:
        pairs.append(("derivative", index[v.derivative]))
    if v.reinit:
        pairs.append(("reinit", True))
    body = attrs(pairs)
    return [f"    <ScalarVariable {head}>", f"      <{element}{(' ' + body) if body else ''}/>",
            "    </ScalarVariable>"]


def fmi3_variable(table: ModelTable, v: Variable) -> list[str]:
    """The typed FMI 3.0 element of ``v`` (with ``<Start>`` and ``<Dimension>`` children)."""
    pairs: list[tuple[str, object]] = [
        ("name", v.name), ("valueReference", v.vr), ("description", _description(v)),
        ("causality", v.causality), ("variability", v.variability), ("initial", _initial(table, v)),
    ]
    if v.type == "Enumeration":
        pairs.append(("declaredType", v.declared_type))
    if v.unit:
        pairs.append(("unit", v.unit))
    pairs += _bounds(v)
    if v.nominal is not None:
        pairs.append(("nominal", repr(v.nominal)))
    children: list[str] = []
    if v.type == "Binary":
        pairs.append(("maxSize", v.max_size))
    if v.type in ("String", "Binary"):
        if has_start_in_xml(table, v):
            children.append(f"      <Start value={quoteattr(_start_text(v))}/>")
    elif has_start_in_xml(table, v):
        pairs.append(("start", _start_text(v)))
    if v.derivative:
        pairs.append(("derivative", table.by_name(v.derivative).vr))
    if v.reinit:
        pairs.append(("reinit", True))
    for d in v.dimensions or ():
        dim = [("start", d)] if isinstance(d, int) else [("valueReference", table.by_name(d).vr)]
        children.append(f"      <Dimension {attrs(dim)}/>")
    if not children:
        return [f"    <{v.type} {attrs(pairs)}/>"]
    return [f"    <{v.type} {attrs(pairs)}>", *children, f"    </{v.type}>"]


def type_definitions_xml(table: ModelTable, fmi_version: int, indent: str) -> list[str]:
    """``<TypeDefinitions>`` with one enumeration type per ``declared_type`` (none: no element)."""
    types: dict[str, Variable] = {}
    for v in table.variables:
        if v.type == "Enumeration" and v.declared_type not in types:
            types[v.declared_type or ""] = v
    if not types:
        return []
    lines = [f"{indent}<TypeDefinitions>"]
    for name, v in types.items():
        items = [f"{attrs([('name', label), ('value', value)])}" for value, label in v.enum or ()]
        if fmi_version == 2:
            lines.append(f"{indent}  <SimpleType name={quoteattr(name)}>")
            lines.append(f"{indent}    <Enumeration>")
            lines += [f"{indent}      <Item {item}/>" for item in items]
            lines += [f"{indent}    </Enumeration>", f"{indent}  </SimpleType>"]
        else:
            lines.append(f"{indent}  <EnumerationType name={quoteattr(name)}>")
            lines += [f"{indent}    <Item {item}/>" for item in items]
            lines.append(f"{indent}  </EnumerationType>")
    lines.append(f"{indent}</TypeDefinitions>")
    return lines


def initial_unknowns(table: ModelTable) -> list[Variable]:
    """Outputs, states and derivatives that are calculated in initialization, by value reference."""
    derivatives = {d.name for _, d in table.states()}
    result = []
    for v in table.variables:
        calculated = not has_start_in_xml(table, v)
        if v.causality == "output" and calculated:
            result.append(v)
        elif v.name in derivatives or (v.name in table.state_names() and calculated):
            result.append(v)
    return result


__all__ = ["attrs", "fmi2_variable", "fmi3_variable", "has_start_in_xml", "initial_unknowns",
           "type_definitions_xml"]
