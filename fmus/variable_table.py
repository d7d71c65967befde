"""Parse and validate the variable tables ``fmus/models/<Name>/variables.toml``.

The format is documented in ``fmus/VARIABLES.md``; the allowed units live in
``fmus/units.toml``. Every validation error names the model, the variable and the fix.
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

logger = logging.getLogger(__name__)

#: Folder of the ``fmus`` package (tables, runtime, models).
PACKAGE_DIR = Path(__file__).resolve().parent
#: The allowed units.
UNITS_FILE = PACKAGE_DIR / "units.toml"

TYPES = ("Float64", "Int32", "Boolean", "String")
CAUSALITIES = ("parameter", "input", "output", "local")
VARIABILITIES = ("fixed", "tunable", "discrete", "continuous")
BASE_UNIT_KEYS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1

_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_IDENT_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_MODEL_KEYS = {"name", "description", "version", "can_get_set_state", "default_experiment"}
_EXPERIMENT_KEYS = {"start", "stop", "step"}
_VARIABLE_KEYS = {
    "name", "vr", "type", "causality", "variability", "unit", "start", "min", "max",
    "min_exclusive", "max_exclusive", "description", "depends_on", "enum",
}
#: Reserved names: the independent variable every modelDescription declares (value reference 0).
RESERVED_NAMES = {"time"}


@dataclass(frozen=True)
class Unit:
    """A unit of ``units.toml``: SI base-unit exponents and an optional factor/offset."""

    name: str
    base: dict[str, float]


@dataclass(frozen=True)
class Variable:
    """One row of a variable table, validated."""

    name: str
    vr: int
    type: str
    causality: str
    variability: str
    unit: str | None = None
    start: float | int | bool | str | None = None
    min: float | int | None = None
    max: float | int | None = None
    min_exclusive: bool = False
    max_exclusive: bool = False
    description: str = ""
    depends_on: tuple[str, ...] | None = None
    enum: tuple[tuple[int, str], ...] | None = None

    @property
    def c_name(self) -> str:
        """The C identifier part (dots become underscores)."""
        return self.name.replace(".", "_")

    @property
    def storage_prefix(self) -> str:
        """``F``, ``I``, ``B`` or ``S``: the storage array of the variable's type."""
        return {"Float64": "F", "Int32": "I", "Boolean": "B", "String": "S"}[self.type]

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
        if self.type == "Float64":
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

    def by_name(self, name: str) -> Variable:
        """The variable called ``name`` (KeyError if absent)."""
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)

    def of_type(self, type_: str) -> list[Variable]:
        """Variables of one type, in value-reference order (the storage index order)."""
        return [v for v in self.variables if v.type == type_]

    def storage_index(self, variable: Variable) -> int:
        """Index of ``variable`` in the storage array of its type."""
        return self.of_type(variable.type).index(variable)

    def content_hash(self) -> str:
        """SHA-256 of the table content (variables, model attributes, used units)."""
        payload = {
            "model": [self.name, self.description, self.version, self.can_get_set_state,
                      self.start_time, self.stop_time, self.step_size],
            "variables": [_variable_record(v) for v in self.variables],
            "units": {k: u.base for k, u in sorted(self.units.items())},
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _variable_record(v: Variable) -> list[Any]:
    return [v.name, v.vr, v.type, v.causality, v.variability, v.unit, v.start, v.min, v.max,
            v.min_exclusive, v.max_exclusive, v.description,
            None if v.depends_on is None else list(v.depends_on),
            None if v.enum is None else [list(e) for e in v.enum]]


def format_number(x: float | int) -> str:
    """Short, exact text of a number: ``1e6`` for 1000000.0, ``0.5686``, ``-1``, ``2.5e-7``."""
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, int):
        text = str(x)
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


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _check_value(ctx: _Context, name: str, type_: str, key: str, value: Any) -> Any:
    """Type-check one value (start/min/max) of a variable and return it normalised."""
    if type_ == "Float64":
        if not _is_number(value) or not math.isfinite(float(value)):
            raise ctx.error(f"{key} = {value!r} must be a finite number (Float64)", name)
        return float(value)
    if type_ == "Int32":
        if not isinstance(value, int) or isinstance(value, bool):
            raise ctx.error(f"{key} = {value!r} must be an integer (Int32)", name)
        if not INT32_MIN <= value <= INT32_MAX:
            raise ctx.error(f"{key} = {value} does not fit in Int32", name)
        return value
    if type_ == "Boolean":
        if not isinstance(value, bool):
            raise ctx.error(f"{key} = {value!r} must be true or false (Boolean)", name)
        return value
    if not isinstance(value, str):
        raise ctx.error(f"{key} = {value!r} must be a string (String)", name)
    if len(value.encode()) >= 1024:
        raise ctx.error(f"{key} is {len(value.encode())} bytes long: at most 1023 fit (FLX_STRING_MAX)", name)
    return value


def _parse_variable(ctx: _Context, raw: Any, position: int, units: dict[str, Unit]) -> Variable:
    if not isinstance(raw, dict):
        raise ctx.error(f"[[variable]] number {position} is not a table")
    name = raw.get("name")
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise ctx.error(
            f"[[variable]] number {position} has name {name!r}: use a C identifier, "
            "dots allowed between parts (e.g. 'kappa' or 'motor.J')"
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
    causality = raw.get("causality")
    if causality not in CAUSALITIES:
        raise ctx.error(f"causality = {causality!r}: expected one of {', '.join(CAUSALITIES)}", name)
    default_variability = (
        "fixed" if causality == "parameter" else ("continuous" if type_ == "Float64" else "discrete")
    )
    variability = raw.get("variability", default_variability)
    if variability not in VARIABILITIES:
        raise ctx.error(f"variability = {variability!r}: expected one of {', '.join(VARIABILITIES)}", name)
    if causality == "parameter" and variability not in ("fixed", "tunable"):
        raise ctx.error(f"a parameter must be variability 'fixed' or 'tunable', not {variability!r}", name)
    if causality != "parameter" and variability in ("fixed", "tunable"):
        raise ctx.error(
            f"variability {variability!r} is only for parameters: use 'continuous' or 'discrete' "
            f"for causality {causality!r}", name)
    if variability == "continuous" and type_ != "Float64":
        raise ctx.error(f"a {type_} variable cannot be continuous: use variability = 'discrete'", name)
    unit = raw.get("unit")
    if unit is not None:
        if type_ != "Float64":
            raise ctx.error(f"unit = {unit!r} given for a {type_} variable: units are for Float64 only", name)
        if unit not in units:
            raise ctx.error(
                f"unknown unit {unit!r}: use one of {', '.join(sorted(units))} or add it to fmus/units.toml",
                name)
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise ctx.error("description must be a string", name)

    enum = None
    if "enum" in raw:
        if type_ != "Int32":
            raise ctx.error(f"enum given for a {type_} variable: enums are for Int32 only", name)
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
            items.append((value, label))
        enum = tuple(sorted(items))

    start = raw.get("start")
    if start is not None:
        start = _check_value(ctx, name, type_, "start", start)
    elif causality in ("parameter", "input"):
        raise ctx.error(f"a {causality} needs a start value: add start = ...", name)

    bounds: dict[str, Any] = {}
    for key in ("min", "max"):
        if key in raw:
            if type_ not in ("Float64", "Int32"):
                raise ctx.error(f"{key} given for a {type_} variable: bounds are for Float64 and Int32", name)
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

    variable = Variable(
        name=name, vr=vr, type=type_, causality=causality, variability=variability, unit=unit,
        start=start, min=low, max=high, description=description, enum=None if enum is None else enum,
        **flags,
    )
    if start is not None and type_ in ("Float64", "Int32"):
        if enum is not None and start not in dict(enum):
            raise ctx.error(f"start = {start} is not one of the enum values {[v for v, _ in enum]}", name)
        if not _within(variable, start):
            raise ctx.error(f"start = {start} is out of range: expected {variable.range_text()}", name)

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
    unknown = set(model) - _MODEL_KEYS
    if unknown:
        raise ctx.error(f"unknown keys in [model]: {sorted(unknown)}: allowed are {sorted(_MODEL_KEYS)}")
    name = model.get("name")
    if not isinstance(name, str) or not _IDENT_RE.match(name):
        raise ctx.error(f"[model] name = {name!r}: use a C identifier (it is the MODEL_IDENTIFIER)")
    if folder_name is not None and name != folder_name:
        raise ctx.error(f"[model] name = {name!r} differs from the folder name {folder_name!r}: make them equal")
    ctx.model = name
    description = model.get("description", "")
    version = str(model.get("version", "1.0"))
    can_get_set = model.get("can_get_set_state", True)
    if not isinstance(can_get_set, bool):
        raise ctx.error("[model] can_get_set_state must be true or false")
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

    raw_variables = data.get("variable", [])
    if not isinstance(raw_variables, list) or not raw_variables:
        raise ctx.error("no [[variable]] entries: declare at least one variable")
    variables = [_parse_variable(ctx, raw, i + 1, units) for i, raw in enumerate(raw_variables)]

    seen_names: dict[str, Variable] = {}
    seen_c: dict[str, Variable] = {}
    seen_vr: dict[int, Variable] = {}
    for v in variables:
        if v.name in seen_names:
            raise ctx.error("the name is used twice: make variable names unique", v.name)
        if v.c_name in seen_c:
            raise ctx.error(
                f"C name {v.c_name!r} clashes with variable {seen_c[v.c_name].name!r} "
                "(dots become underscores): rename one", v.name)
        if v.vr in seen_vr:
            raise ctx.error(
                f"value reference {v.vr} is already used by {seen_vr[v.vr].name!r}: "
                "give each variable its own vr", v.name)
        seen_names[v.name], seen_c[v.c_name], seen_vr[v.vr] = v, v, v
    inputs = {v.name for v in variables if v.causality == "input"}
    for v in variables:
        for dep in v.depends_on or ():
            if dep not in inputs:
                raise ctx.error(
                    f"depends_on names {dep!r}, which is not an input of {name}: "
                    f"use one of {sorted(inputs) or 'no inputs (use [])'}", v.name)

    used_units = {v.unit for v in variables if v.unit} | {"s"}
    missing = used_units - set(units)
    if missing:
        raise ctx.error(f"units {sorted(missing)} are not in fmus/units.toml: add them")
    return ModelTable(
        name=name, description=description, version=version, can_get_set_state=can_get_set,
        start_time=start_time, stop_time=stop_time, step_size=step_size,
        variables=tuple(sorted(variables, key=lambda v: v.vr)),
        units={u: units[u] for u in sorted(used_units)}, source=path,
    )


def load_table(path: Path, *, units: dict[str, Unit] | None = None) -> ModelTable:
    """Read and validate ``path`` (a ``variables.toml``); see :func:`parse_table`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise VariableTableError(f"cannot read the variable table {path}: {exc}") from exc
    return parse_table(text, path=path, folder_name=path.parent.name, units=units)
