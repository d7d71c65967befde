"""Rules of a variable table that relate variables to each other.

Unique names and value references, ``depends_on`` naming inputs (or, with model exchange,
continuous states), array ``dimensions`` naming structural parameters, start values sized by
the start dimensions, ``derivative`` naming a state, event indicators and ``reinit`` only with
model exchange, and which features need FMI 3.0. Called by
:func:`fmus.variable_table.parse_table`; every message names the model, the variable and the fix.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from fmus.errors import VariableTableError
from fmus.fmi_types import FMI2_ENUM_RANGE, FMI3_ONLY_TYPES

if TYPE_CHECKING:
    from fmus.variable_table import ModelTable, Variable

ErrorFactory = Callable[..., VariableTableError]


def check_table(table: ModelTable, error: ErrorFactory) -> None:
    """Raise ``error(message, variable)`` for the first violated rule of ``table``."""
    _check_unique(table, error)
    _check_structural_parameters(table, error)
    _check_dimensions(table, error)
    _check_states(table, error)
    _check_dependencies(table, error)
    _check_enumerations(table, error)


def _check_unique(table: ModelTable, error: ErrorFactory) -> None:
    seen_names: dict[str, Variable] = {}
    seen_c: dict[str, Variable] = {}
    seen_vr: dict[int, Variable] = {}
    for v in table.variables:
        if v.name in seen_names:
            raise error("the name is used twice: make variable names unique", v.name)
        if v.c_name in seen_c:
            raise error(
                f"C name {v.c_name!r} clashes with variable {seen_c[v.c_name].name!r} "
                "(dots become underscores, der(x) becomes der_x): rename one", v.name)
        if v.vr in seen_vr:
            raise error(
                f"value reference {v.vr} is already used by {seen_vr[v.vr].name!r}: "
                "give each variable its own vr", v.name)
        seen_names[v.name], seen_c[v.c_name], seen_vr[v.vr] = v, v, v


def _check_structural_parameters(table: ModelTable, error: ErrorFactory) -> None:
    for v in table.variables:
        if v.causality != "structuralParameter":
            continue
        if v.type != "UInt64":
            raise error(f"a structural parameter must be type = \"UInt64\" (array sizes), not {v.type!r}", v.name)
        if v.dimensions is not None:
            raise error("a structural parameter must be a scalar", v.name)
        if v.max is None:
            raise error("a structural parameter needs max = ... (it sets the storage of the arrays it sizes)",
                        v.name)


def _check_dimensions(table: ModelTable, error: ErrorFactory) -> None:
    for v in table.variables:
        for d in v.dimensions or ():
            if isinstance(d, int):
                continue
            try:
                sp = table.by_name(d)
            except KeyError:
                raise error(f"dimension {d!r} names no variable: use a size or a structural parameter",
                            v.name) from None
            if sp.causality != "structuralParameter":
                raise error(f"dimension {d!r} is a {sp.causality}: a dimension must name a variable with "
                            "causality = \"structuralParameter\"", v.name)
        if v.dimensions is not None and isinstance(v.start, tuple):
            shape = table.start_shape(v)
            expected = math.prod(shape)
            if len(v.start) != expected:
                raise error(f"start has {len(v.start)} values but the dimensions {list(shape)} (at the start "
                            f"values of the structural parameters) need {expected}", v.name)


def _check_states(table: ModelTable, error: ErrorFactory) -> None:
    derivative_of: dict[str, Variable] = {}
    for v in table.variables:
        if v.event_indicator and not table.model_exchange:
            raise error('event_indicator = true needs [model] interfaces = [..., "model-exchange"]', v.name)
        if not v.derivative:
            continue
        if not table.model_exchange:
            raise error('derivative needs [model] interfaces = [..., "model-exchange"]', v.name)
        try:
            state = table.by_name(v.derivative)
        except KeyError:
            raise error(f"derivative = {v.derivative!r} names no variable: name the state", v.name) from None
        if (state.type != "Float64" or state.variability != "continuous"
                or state.causality not in ("output", "local") or state.derivative):
            raise error(f"derivative = {v.derivative!r}: a state must be a continuous Float64 output or local "
                        "(not a parameter, an input or another derivative)", v.name)
        if state.name in derivative_of:
            raise error(f"{state.name!r} is already the state of {derivative_of[state.name].name!r}", v.name)
        if state.dimensions != v.dimensions:
            raise error(f"dimensions {list(v.dimensions or [])} differ from those of its state {state.name!r} "
                        f"({list(state.dimensions or [])}): give both the same", v.name)
        derivative_of[state.name] = v
    for v in table.variables:
        if v.reinit and v.name not in derivative_of:
            raise error("reinit = true is for continuous states (variables named by a derivative)", v.name)


def _check_dependencies(table: ModelTable, error: ErrorFactory) -> None:
    inputs = {v.name for v in table.variables if v.causality == "input"}
    states = table.state_names() if table.model_exchange else set()
    allowed = inputs | states
    for v in table.variables:
        for dep in v.depends_on or ():
            if dep not in allowed:
                what = "an input" + (" or a continuous state" if states else "")
                raise error(
                    f"depends_on names {dep!r}, which is not {what} of {table.name}: "
                    f"use one of {sorted(allowed) or 'no inputs (use [])'}", v.name)


def _check_enumerations(table: ModelTable, error: ErrorFactory) -> None:
    items: dict[str, tuple[Variable, object]] = {}
    for v in table.variables:
        if v.type != "Enumeration":
            continue
        previous = items.setdefault(v.declared_type or "", (v, v.enum))
        if previous[1] != v.enum:
            raise error(f"declared_type {v.declared_type!r} is also used by {previous[0].name!r} with other "
                        "items: give both the same enum or another declared_type", v.name)


def fmi3_only_features(table: ModelTable) -> list[tuple[Variable, str]]:
    """``(variable, feature)`` for every use of a feature that FMI 2.0 cannot express."""
    found = []
    for v in table.variables:
        if v.type in FMI3_ONLY_TYPES:
            found.append((v, f"type {v.type}"))
        elif v.causality == "structuralParameter":
            found.append((v, "causality structuralParameter"))
        elif v.dimensions is not None:
            found.append((v, f"an array (dimensions = {list(v.dimensions)})"))
        elif v.type == "Enumeration" and any(not FMI2_ENUM_RANGE[0] <= x <= FMI2_ENUM_RANGE[1]
                                             for x, _ in v.enum or ()):
            found.append((v, "an Enumeration value outside the Int32 range"))
    return found
