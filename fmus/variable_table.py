"""Parse and validate the variable tables ``fmus/models/<Name>/variables.toml``.

The format is documented in ``fmus/VARIABLES.md``; the allowed units live in
``fmus/units.toml``; the types in :mod:`fmus.fmi_types`; the rules that relate variables to
each other (dimensions, states, event indicators, dependencies) in :mod:`fmus.table_checks`.
Every validation error names the model, the variable and the fix.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from fmus.errors import VariableTableError
from fmus.fmi_types import BINARY_DEFAULT_MAX_SIZE, BINARY_LIMIT, TYPES as FMI_TYPES, FmiType
from fmus.variable_keys import (NAME_RE, check_typed, flatten, is_number, parse_dimensions, parse_enum,
                                parse_model_exchange_keys)

logger = logging.getLogger(__name__)

#: Folder of the ``fmus`` package (tables, runtime, models).
PACKAGE_DIR = Path(__file__).resolve().parent
#: The allowed units.
UNITS_FILE = PACKAGE_DIR / "units.toml"

TYPES = tuple(FMI_TYPES)
CAUSALITIES = ("parameter", "structuralParameter", "input", "output", "local")
VARIABILITIES = ("fixed", "tunable", "discrete", "continuous")
INTERFACES = ("co-simulation", "model-exchange")
DEFAULT_INTERFACES = ("co-simulation",)
BASE_UNIT_KEYS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1

_NAME_RE = NAME_RE
_IDENT_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_MODEL_KEYS = {"name", "description", "version", "can_get_set_state", "default_experiment", "interfaces"}
_EXPERIMENT_KEYS = {"start", "stop", "step"}
_VARIABLE_KEYS = {
    "name", "vr", "type", "causality", "variability", "unit", "start", "min", "max",
    "min_exclusive", "max_exclusive", "description", "depends_on", "enum", "declared_type",
    "dimensions", "derivative", "event_indicator", "nominal", "reinit", "max_size",
}
_PARAMETER_CAUSALITIES = ("parameter", "structuralParameter")
#: Reserved names: the independent variable every modelDescription declares (value reference 0).
RESERVED_NAMES = {"time"}


@dataclass(frozen=True)
class Unit:
    """A unit of ``units.toml``: SI base-unit exponents and an optional factor/offset."""

    name: str
    base: dict[str, float]


@dataclass(frozen=True)
class Variable:
    """One row of a variable table, validated.

    ``start`` of an array is the flat, row-major tuple of its elements; ``dimensions`` holds
    fixed sizes (int) and names of structural parameters (str); ``None`` for scalars.
    """

    name: str
    vr: int
    type: str
    causality: str
    variability: str
    unit: str | None = None
    start: Any = None
    min: float | int | None = None
    max: float | int | None = None
    min_exclusive: bool = False
    max_exclusive: bool = False
    description: str = ""
    depends_on: tuple[str, ...] | None = None
    enum: tuple[tuple[int, str], ...] | None = None
    declared_type: str | None = None
    dimensions: tuple[int | str, ...] | None = None
    derivative: str | None = None
    event_indicator: bool = False
    nominal: float | None = None
    reinit: bool = False
    max_size: int | None = None

    @property
    def c_name(self) -> str:
        """The C identifier part (dots become underscores, ``der(x)`` becomes ``der_x``)."""
        name = self.name
        if name.startswith("der(") and name.endswith(")"):
            name = "der_" + name[4:-1]
        return name.replace(".", "_")

    @property
    def fmi_type(self) -> FmiType:
        """The :class:`fmus.fmi_types.FmiType` of the variable."""
        return FMI_TYPES[self.type]

    @property
    def storage_prefix(self) -> str:
        """Prefix of the storage index in ``variables.h`` (``F``, ``I``, ``U64`` ...)."""
        return self.fmi_type.prefix

    @property
    def is_array(self) -> bool:
        """True when the variable has ``dimensions``."""
        return self.dimensions is not None

    def range_text(self) -> str:
        """The allowed range as shown in messages, e.g. ``"0 < kappa <= 1e6"``."""
        if self.enum is not None:
            return "one of " + ", ".join(f"{value} ({label})" for value, label in self.enum)
        low = None if self.min is None else f"{format_number(self.min)} {'<' if self.min_exclusive else '<='} "
        high = None if self.max is None else f" {'<' if self.max_exclusive else '<='} {format_number(self.max)}"
        if low and high:
            return f"{low}{self.name}{high}"
        if low:
            return f"{self.name} {'>' if self.min_exclusive else '>='} {format_number(self.min)}"
        if high:
            return f"{self.name}{high}"
        if self.fmi_type.kind == "float":
            return f"{self.name} finite"
        return f"any {self.type} value"


@dataclass(frozen=True)
class ModelTable:
    """A validated variable table of one model."""

    name: str
    description: str
    version: str
    can_get_set_state: bool
    start_time: float
    stop_time: float | None
    step_size: float | None
    variables: tuple[Variable, ...]
    units: dict[str, Unit] = field(default_factory=dict)
    source: Path | None = None
    interfaces: tuple[str, ...] = DEFAULT_INTERFACES

    def by_name(self, name: str) -> Variable:
        """The variable called ``name`` (KeyError if absent)."""
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)

    def of_type(self, type_: str) -> list[Variable]:
        """Variables of one type, in value-reference order (the storage index order)."""
        return [v for v in self.variables if v.type == type_]

    @property
    def model_exchange(self) -> bool:
        """True when the FMU provides model exchange."""
        return "model-exchange" in self.interfaces

    @property
    def co_simulation(self) -> bool:
        """True when the FMU provides co-simulation."""
        return "co-simulation" in self.interfaces

    def capacity(self, variable: Variable) -> int:
        """Storage slots of ``variable``: 1 for scalars, the product of the largest dimensions
        (a structural parameter's ``max``) for arrays, ``max_size`` bytes for Binary."""
        if variable.type == "Binary":
            return variable.max_size or BINARY_DEFAULT_MAX_SIZE
        size = 1
        for d in variable.dimensions or ():
            size *= d if isinstance(d, int) else int(self.by_name(d).max)  # type: ignore[arg-type]
        return size

    def start_shape(self, variable: Variable) -> tuple[int, ...]:
        """The dimensions of ``variable`` at the start values of the structural parameters."""
        return tuple(d if isinstance(d, int) else int(self.by_name(d).start)  # type: ignore[arg-type]
                     for d in variable.dimensions or ())

    def storage_index(self, variable: Variable) -> int:
        """Index of (the first element of) ``variable`` in the storage array of its type."""
        index = 0
        for v in self.of_type(variable.type):
            if v is variable:
                return index
            index += 1 if v.type == "Binary" else self.capacity(v)
        raise KeyError(variable.name)

    def storage_size(self, type_: str) -> int:
        """Elements of the storage array of ``type_`` (Binary: number of variables)."""
        vs = self.of_type(type_)
        return len(vs) if type_ == "Binary" else sum(self.capacity(v) for v in vs)

    def states(self) -> list[tuple[Variable, Variable]]:
        """``(state, derivative)`` pairs in the order of the derivatives' value references
        (the order of the continuous-state vector)."""
        return [(self.by_name(v.derivative), v) for v in self.variables if v.derivative]

    def event_indicators(self) -> list[Variable]:
        """The event-indicator variables, in value-reference order."""
        return [v for v in self.variables if v.event_indicator]

    def state_names(self) -> set[str]:
        """Names of the continuous states (variables named by a ``derivative``)."""
        return {v.derivative for v in self.variables if v.derivative}

    def fmi3_only(self) -> list[tuple[Variable, str]]:
        """Variables using a feature FMI 2.0 cannot express, with the feature."""
        from fmus.table_checks import fmi3_only_features

        return fmi3_only_features(self)

    def check_fmi_version(self, fmi_version: int) -> None:
        """Raise :class:`VariableTableError` if the table cannot be built for ``fmi_version``."""
        if fmi_version == 2:
            problems = self.fmi3_only()
            if problems:
                v, what = problems[0]
                more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
                raise VariableTableError(
                    f"{self.name}.{v.name}: {what} exists in FMI 3.0 only{more}: build {self.name} "
                    "for FMI 3 only (fmi_version=3)")

    def content_hash(self) -> str:
        """SHA-256 of the table content (variables, model attributes, used units)."""
        model: list[Any] = [self.name, self.description, self.version, self.can_get_set_state,
                            self.start_time, self.stop_time, self.step_size]
        if self.interfaces != DEFAULT_INTERFACES:
            model.append(list(self.interfaces))
        payload = {
            "model": model,
            "variables": [_variable_record(v) for v in self.variables],
            "units": {k: u.base for k, u in sorted(self.units.items())},
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


_EXTENDED_FIELDS = ("declared_type", "dimensions", "derivative", "event_indicator", "nominal", "reinit",
                    "max_size")


def _variable_record(v: Variable) -> list[Any]:
    record: list[Any] = [
        v.name, v.vr, v.type, v.causality, v.variability, v.unit,
        list(v.start) if isinstance(v.start, tuple) else v.start, v.min, v.max,
        v.min_exclusive, v.max_exclusive, v.description,
        None if v.depends_on is None else list(v.depends_on),
        None if v.enum is None else [list(e) for e in v.enum]]
    extended = {k: getattr(v, k) for k in _EXTENDED_FIELDS if getattr(v, k) not in (None, False)}
    if extended:  # only tables that use the newer keys hash them (older tokens stay stable)
        record.append({k: list(x) if isinstance(x, tuple) else x for k, x in extended.items()})
    return record


def format_number(x: float | int) -> str:
    """Short, exact text of a number: ``1e6`` for 1000000.0, ``0.5686``, ``-1``, ``2.5e-7``."""
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, int):
        text = str(x)
        if abs(x) >= 2**53:
            return text  # exact (64-bit integers)
    else:
        text = repr(float(x))
        if text.endswith(".0"):
            text = text[:-2]
    if "e" in text:
        mantissa, exponent = text.split("e")
        return f"{mantissa}e{int(exponent)}"
    digits = text.lstrip("-")
    sign = "-" if text.startswith("-") else ""
    if "." not in digits and len(digits) >= 5 and digits.endswith("0000"):
        stripped = digits.rstrip("0")
        exponent = len(digits) - 1
        mantissa = stripped[0] + ("." + stripped[1:] if len(stripped) > 1 else "")
        return f"{sign}{mantissa}e{exponent}"
    return text


def load_units(path: Path = UNITS_FILE) -> dict[str, Unit]:
    """Read ``units.toml``.

    Raises
    ------
    VariableTableError
        If the file is malformed or uses an unknown base-unit key.
    """
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise VariableTableError(f"cannot read the unit table {path}: {exc}") from exc
    units: dict[str, Unit] = {}
    for name, base in data.get("units", {}).items():
        unknown = set(base) - set(BASE_UNIT_KEYS)
        if unknown:
            raise VariableTableError(
                f"{path}: unit {name!r} has unknown keys {sorted(unknown)}: "
                f"use the FMI BaseUnit attributes {', '.join(BASE_UNIT_KEYS)}"
            )
        units[name] = Unit(name=name, base={k: base[k] for k in BASE_UNIT_KEYS if k in base})
    return units


class _Context:
    """Formats errors with the model name and the table path."""

    def __init__(self, model: str, path: Path | None) -> None:
        self.model = model
        self.path = path

    def error(self, message: str, variable: str | None = None) -> VariableTableError:
        where = f"{self.model}.{variable}" if variable else self.model
        origin = f" ({self.path})" if self.path else ""
        return VariableTableError(f"{where}: {message}{origin}")


_is_number = is_number
_check_value = check_typed


def _parse_variable(ctx: _Context, raw: Any, position: int, units: dict[str, Unit]) -> Variable:
    if not isinstance(raw, dict):
        raise ctx.error(f"[[variable]] number {position} is not a table")
    name = raw.get("name")
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise ctx.error(
            f"[[variable]] number {position} has name {name!r}: use a C identifier, "
            "dots allowed between parts (e.g. 'kappa' or 'motor.J'), or der(<name>)"
        )
    unknown = set(raw) - _VARIABLE_KEYS
    if unknown:
        raise ctx.error(f"unknown keys {sorted(unknown)}: allowed are {sorted(_VARIABLE_KEYS)}", name)
    if name in RESERVED_NAMES:
        raise ctx.error(f"the name {name!r} is reserved for the independent variable: rename it", name)
    vr = raw.get("vr")
    if not isinstance(vr, int) or isinstance(vr, bool) or not 1 <= vr <= 2**32 - 1:
        raise ctx.error(f"vr = {vr!r}: give an explicit integer value reference >= 1", name)
    type_ = raw.get("type")
    if type_ not in TYPES:
        raise ctx.error(f"type = {type_!r}: expected one of {', '.join(TYPES)}", name)
    kind = FMI_TYPES[type_].kind
    causality = raw.get("causality")
    if causality not in CAUSALITIES:
        raise ctx.error(f"causality = {causality!r}: expected one of {', '.join(CAUSALITIES)}", name)
    default_variability = (
        "fixed" if causality in _PARAMETER_CAUSALITIES else ("continuous" if kind == "float" else "discrete")
    )
    variability = raw.get("variability", default_variability)
    if variability not in VARIABILITIES:
        raise ctx.error(f"variability = {variability!r}: expected one of {', '.join(VARIABILITIES)}", name)
    if causality in _PARAMETER_CAUSALITIES and variability not in ("fixed", "tunable"):
        raise ctx.error(f"a {causality} must be variability 'fixed' or 'tunable', not {variability!r}", name)
    if causality not in _PARAMETER_CAUSALITIES and variability in ("fixed", "tunable"):
        raise ctx.error(
            f"variability {variability!r} is only for parameters: use 'continuous' or 'discrete' "
            f"for causality {causality!r}", name)
    if variability == "continuous" and kind != "float":
        raise ctx.error(f"a {type_} variable cannot be continuous: use variability = 'discrete'", name)
    unit = raw.get("unit")
    if unit is not None:
        if kind != "float":
            raise ctx.error(f"unit = {unit!r} given for a {type_} variable: units are for Float64 and Float32 only",
                            name)
        if unit not in units:
            raise ctx.error(
                f"unknown unit {unit!r}: use one of {', '.join(sorted(units))} or add it to fmus/units.toml",
                name)
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise ctx.error("description must be a string", name)

    enum = parse_enum(ctx, raw, name, type_)
    declared_type = raw.get("declared_type")
    if declared_type is not None:
        if type_ != "Enumeration" or not isinstance(declared_type, str) or not _NAME_RE.match(declared_type):
            raise ctx.error("declared_type is for Enumeration variables: give a type name like 'Color'", name)
    elif type_ == "Enumeration":
        declared_type = f"{name}_type"
    dimensions = parse_dimensions(ctx, raw, name, type_)
    max_size = raw.get("max_size")
    if max_size is not None:
        if type_ != "Binary":
            raise ctx.error("max_size is for Binary variables only", name)
        if not isinstance(max_size, int) or isinstance(max_size, bool) or not 1 <= max_size <= BINARY_LIMIT:
            raise ctx.error(f"max_size = {max_size!r}: give a number of bytes in 1 .. {BINARY_LIMIT}", name)
    elif type_ == "Binary":
        max_size = BINARY_DEFAULT_MAX_SIZE

    start = raw.get("start")
    if start is not None:
        if dimensions is not None:
            flat = flatten(start) if isinstance(start, list) else None
            if flat is None:
                raise ctx.error("start of an array must be a list (nested or flat, row-major)", name)
            start = tuple(_check_value(ctx, name, type_, "start element", x) for x in flat)
        elif isinstance(start, list):
            raise ctx.error("start is a list but the variable has no dimensions: add dimensions = [...]", name)
        else:
            start = _check_value(ctx, name, type_, "start", start)
        if type_ == "Binary" and len(bytes.fromhex(start)) > max_size:  # type: ignore[operator]
            raise ctx.error(f"start is {len(bytes.fromhex(start))} bytes long: expected at most max_size = "
                            f"{max_size}", name)
    elif causality in ("parameter", "structuralParameter", "input"):
        raise ctx.error(f"a {causality} needs a start value: add start = ...", name)

    bounds: dict[str, Any] = {}
    for key in ("min", "max"):
        if key in raw:
            if kind not in ("float", "int"):
                raise ctx.error(f"{key} given for a {type_} variable: bounds are for numbers (Float*, Int*, UInt*)",
                                name)
            bounds[key] = _check_value(ctx, name, type_, key, raw[key])
    if enum is not None:
        if "min" in bounds or "max" in bounds:
            raise ctx.error("give either enum or min/max, not both (the enum defines the allowed values)", name)
        bounds = {"min": enum[0][0], "max": enum[-1][0]}
    flags = {}
    for key, bound in (("min_exclusive", "min"), ("max_exclusive", "max")):
        value = raw.get(key, False)
        if not isinstance(value, bool):
            raise ctx.error(f"{key} must be true or false", name)
        if value and bound not in bounds:
            raise ctx.error(f"{key} = true needs {bound}: add {bound} = ...", name)
        flags[key] = value
    low, high = bounds.get("min"), bounds.get("max")
    if low is not None and high is not None:
        if low > high or (low == high and (flags["min_exclusive"] or flags["max_exclusive"])):
            raise ctx.error(f"empty range: min = {low}, max = {high}: make min < max", name)

    extra = parse_model_exchange_keys(ctx, raw, name, type_, causality, variability)
    variable = Variable(
        name=name, vr=vr, type=type_, causality=causality, variability=variability, unit=unit,
        start=start, min=low, max=high, description=description, enum=None if enum is None else enum,
        declared_type=declared_type, dimensions=dimensions, max_size=max_size, **flags, **extra,
    )
    if start is not None and kind in ("float", "int", "enum"):
        for x in start if isinstance(start, tuple) else (start,):
            if enum is not None and x not in dict(enum):
                raise ctx.error(f"start = {x} is not one of the enum values {[v for v, _ in enum]}", name)
            if not _within(variable, x):
                raise ctx.error(f"start = {x} is out of range: expected {variable.range_text()}", name)

    depends_on = raw.get("depends_on")
    if depends_on is not None:
        if causality != "output":
            raise ctx.error(f"depends_on is for outputs only (this is a {causality})", name)
        if not isinstance(depends_on, list) or not all(isinstance(d, str) for d in depends_on):
            raise ctx.error('depends_on must be a list of input names, e.g. ["tau1"]', name)
        if len(set(depends_on)) != len(depends_on):
            raise ctx.error(f"depends_on lists an input twice: {depends_on}", name)
        variable = replace(variable, depends_on=tuple(depends_on))
    return variable


def _within(v: Variable, x: float | int) -> bool:
    if v.min is not None and (x <= v.min if v.min_exclusive else x < v.min):
        return False
    if v.max is not None and (x >= v.max if v.max_exclusive else x > v.max):
        return False
    return True


def _parse_model(ctx: _Context, model: dict[str, Any], folder_name: str | None) -> dict[str, Any]:
    unknown = set(model) - _MODEL_KEYS
    if unknown:
        raise ctx.error(f"unknown keys in [model]: {sorted(unknown)}: allowed are {sorted(_MODEL_KEYS)}")
    name = model.get("name")
    if not isinstance(name, str) or not _IDENT_RE.match(name):
        raise ctx.error(f"[model] name = {name!r}: use a C identifier (it is the MODEL_IDENTIFIER)")
    if folder_name is not None and name != folder_name:
        raise ctx.error(f"[model] name = {name!r} differs from the folder name {folder_name!r}: make them equal")
    ctx.model = name
    can_get_set = model.get("can_get_set_state", True)
    if not isinstance(can_get_set, bool):
        raise ctx.error("[model] can_get_set_state must be true or false")
    interfaces = model.get("interfaces", list(DEFAULT_INTERFACES))
    if (not isinstance(interfaces, list) or not interfaces or len(set(interfaces)) != len(interfaces)
            or not set(interfaces) <= set(INTERFACES)):
        raise ctx.error(f"[model] interfaces = {interfaces!r}: give a non-empty list of {list(INTERFACES)}")
    experiment = model.get("default_experiment", {})
    if not isinstance(experiment, dict) or set(experiment) - _EXPERIMENT_KEYS:
        raise ctx.error(f"[model.default_experiment] allows only {sorted(_EXPERIMENT_KEYS)}")
    for key, value in experiment.items():
        if not _is_number(value) or not math.isfinite(value):
            raise ctx.error(f"[model.default_experiment] {key} = {value!r} must be a finite number")
    start_time = float(experiment.get("start", 0.0))
    stop_time = float(experiment["stop"]) if "stop" in experiment else None
    step_size = float(experiment["step"]) if "step" in experiment else None
    if stop_time is not None and stop_time <= start_time:
        raise ctx.error(f"[model.default_experiment] stop = {stop_time} must be > start = {start_time}")
    if step_size is not None and step_size <= 0:
        raise ctx.error(f"[model.default_experiment] step = {step_size} must be > 0")
    return dict(name=name, description=model.get("description", ""), version=str(model.get("version", "1.0")),
                can_get_set_state=can_get_set, start_time=start_time, stop_time=stop_time, step_size=step_size,
                interfaces=tuple(i for i in INTERFACES if i in interfaces))


def parse_table(text: str, *, path: Path | None = None, folder_name: str | None = None,
                units: dict[str, Unit] | None = None) -> ModelTable:
    """Parse and validate the text of a ``variables.toml``.

    Parameters
    ----------
    text
        TOML text of the table.
    path
        Where it came from (for messages).
    folder_name
        The model folder's name; ``[model] name`` must equal it.
    units
        Allowed units (default: ``fmus/units.toml``).

    Returns
    -------
    ModelTable
        The validated table, variables sorted by value reference.

    Raises
    ------
    VariableTableError
        On any violation of the rules in ``fmus/VARIABLES.md``.
    """
    from fmus.table_checks import check_table

    units = load_units() if units is None else units
    label = folder_name or (path.parent.name if path else "<table>")
    ctx = _Context(label, path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ctx.error(f"invalid TOML: {exc}") from exc
    model = data.get("model")
    if not isinstance(model, dict):
        raise ctx.error("missing [model] table with name, description, version")
    unknown = set(data) - {"model", "variable"}
    if unknown:
        raise ctx.error(f"unknown top-level keys {sorted(unknown)}: only [model] and [[variable]] are allowed")
    attributes = _parse_model(ctx, model, folder_name)

    raw_variables = data.get("variable", [])
    if not isinstance(raw_variables, list) or not raw_variables:
        raise ctx.error("no [[variable]] entries: declare at least one variable")
    variables = [_parse_variable(ctx, raw, i + 1, units) for i, raw in enumerate(raw_variables)]
    used_units = {v.unit for v in variables if v.unit} | {"s"}
    missing = used_units - set(units)
    if missing:
        raise ctx.error(f"units {sorted(missing)} are not in fmus/units.toml: add them")
    table = ModelTable(
        **attributes, variables=tuple(sorted(variables, key=lambda v: v.vr)),
        units={u: units[u] for u in sorted(used_units)}, source=path,
    )
    check_table(table, ctx.error)
    return table


def load_table(path: Path, *, units: dict[str, Unit] | None = None) -> ModelTable:
    """Read and validate ``path`` (a ``variables.toml``); see :func:`parse_table`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise VariableTableError(f"cannot read the variable table {path}: {exc}") from exc
    return parse_table(text, path=path, folder_name=path.parent.name, units=units)
