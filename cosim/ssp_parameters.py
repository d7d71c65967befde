"""Start values from SSP parameter bindings (SSP 1.0 section "ParameterBindings"), as
`cosim.ssp_import` applies them.

Each ``ssd:ParameterBinding`` of a system or component contributes the parameters of its
``ssv:ParameterSet`` (inline in ``ssd:ParameterValues`` or a ``source`` file; ``sourceBase=
"component"``: a file inside the FMU), with its ``prefix`` prepended to every name, then renamed and
transformed by its ``ssd:ParameterMapping`` (inline ``ssm:ParameterMapping`` or an ``.ssm`` file:
``ssc:LinearTransformation``, Boolean / Integer / Enumeration mapping transformations,
``suppressUnitConversion``). Names are hierarchical below the binding's element (``sub.comp.var``
at the top level, a top-level parameter connector's name, or a bare variable name at a
component). When several levels set one parameter the highest level wins; within one level the
later binding (SSP 1.0). A Real value with a ``unit`` (an ``ssc:Unit`` of the parameter set's
``ssv:Units`` or the SSD's ``ssd:Units``) is converted to the FMU variable's unit. A name that
matches nothing is ignored, as the standard says (with a warning).
"""

from __future__ import annotations

import logging
import urllib.parse
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from typing import Any

from cosim.errors import FmuFileError, SystemDefinitionError
from cosim.fmi_types import TYPES
from cosim.fmu_file import VariableInfo, _escapes
from cosim.ssp_common import NS, SSM_TYPE, SSV_TYPE, local, parse_bool, parse_float, parse_int, prefixed, q, \
    read_ssv_value
from cosim.ssp_structure import TRANSFORMATIONS, ComponentNode, Reader, Tree, Units, dimensions, unit_table, where
from cosim.system import System

logger = logging.getLogger(__name__)


@dataclass
class Value:
    """One parameter value on its way to a variable."""

    kind: str                  # Real, Integer, Boolean, String, Enumeration, Binary
    value: Any
    unit: str | None
    units: Units               # the parameter set's own ssv:Units
    convert_units: bool = True


def transform(el: ET.Element, v: Value, what: str) -> Value:
    """Apply an ``ssc:`` transformation of a mapping entry."""
    tag = local(el.tag)
    if tag == "LinearTransformation":
        if v.kind != "Real":
            raise SystemDefinitionError(f"{what}: ssc:LinearTransformation applies to Real values, not {v.kind}")
        factor = parse_float(el.get("factor", "1"), what)
        offset = parse_float(el.get("offset", "0"), what)
        return Value(v.kind, v.value * factor + offset, v.unit, v.units, v.convert_units)
    parse = {"BooleanMappingTransformation": lambda s: parse_bool(s, what),
             "IntegerMappingTransformation": lambda s: parse_int(s, what),
             "EnumerationMappingTransformation": lambda s: s}[tag]
    for entry in el.findall("ssc:MapEntry", NS):
        if parse(entry.get("source")) == v.value:
            return Value(v.kind, parse(entry.get("target")), v.unit, v.units, v.convert_units)
    return v


def convert_unit(v: Value, info: VariableInfo, what: str, ssd_units: Units) -> Any:
    """The value in the FMU variable's unit."""
    if v.kind != "Real" or not v.unit:
        return v.value
    src = v.units.get(v.unit, ssd_units.get(v.unit))
    if src is None:
        raise SystemDefinitionError(f"{what}: unknown unit '{v.unit}' (not defined in the parameter set's ssv:Units "
                                    "nor in the SSD's ssd:Units)")
    if not v.convert_units or info.unit in (None, v.unit):
        return v.value
    dst = info.base_unit
    if dst is None:
        raise SystemDefinitionError(
            f"{what}: the value is in '{v.unit}' but the FMU variable is in '{info.unit}' without a base-unit "
            "definition; cannot convert"
        )
    if dimensions(src) != dimensions(dst):
        raise SystemDefinitionError(f"{what}: unit '{v.unit}' cannot be converted to the FMU's '{info.unit}'")
    si = v.value * src["factor"] + src["offset"]
    return (si - dst.get("offset", 0.0)) / dst.get("factor", 1.0)


def python_value(v: Any, info: VariableInfo | None) -> Any:
    """Match the FMU variable's kind where SSV says less (an ssv:Integer for a Float64 ...)."""
    if info is None:
        return v
    kind = TYPES[info.type].kind if info.type in TYPES else ""
    if kind == "float" and isinstance(v, int) and not isinstance(v, bool):
        return float(v)
    if kind == "int" and info.type != "Enumeration" and isinstance(v, float) and v.is_integer():
        return int(v)
    return v


def _referenced(reader: Reader, source: str, base: str, comp: ComponentNode | None, what: str) -> ET.Element:
    if base == "component":
        if comp is None:
            raise SystemDefinitionError(f"{what}: sourceBase='component' on a system binding")
        member = urllib.parse.unquote(source)
        if _escapes(member):
            raise FmuFileError(f"{what}: source {source!r} points outside the FMU (zip-slip); refusing it")
        with zipfile.ZipFile(comp.source) as zf:
            if member not in zf.namelist():
                raise SystemDefinitionError(f"{what}: {member!r} is not in the FMU {comp.source.name}")
            try:
                return ET.fromstring(zf.read(member))
            except ET.ParseError as exc:
                raise SystemDefinitionError(f"{what}: {member} is not valid XML: {exc}") from exc
    return reader.xml(reader.resolve(source, what), what)


def parameter_sets(reader: Reader, b: ET.Element, comp: ComponentNode | None,
                   what: str) -> list[tuple[ET.Element, Units]]:
    """The ``ssv:ParameterSet`` elements of one binding, with their own unit tables."""
    out = []
    source = b.get("source")
    if source:
        root = _referenced(reader, source, b.get("sourceBase", "SSD"), comp, what)
        if root.tag != q("ssv:ParameterSet"):
            raise SystemDefinitionError(f"{what}: {source} is not an ssv:ParameterSet (root {prefixed(root.tag)})")
        out.append(root)
    out.extend(b.findall("ssd:ParameterValues/ssv:ParameterSet", NS))
    return [(p, unit_table(p, "ssv:Units")) for p in out]


def mapping(reader: Reader, b: ET.Element, comp: ComponentNode | None,
            what: str) -> dict[str, tuple[str, ET.Element | None, bool]]:
    """``{source name: (target name, transformation or None, suppressUnitConversion)}`` of a binding."""
    el = b.find("ssd:ParameterMapping", NS)
    if el is None:
        return {}
    if el.get("type", SSM_TYPE) != SSM_TYPE:
        raise SystemDefinitionError(f"{what}: parameter mapping type {el.get('type')!r} is not supported")
    if el.get("source"):
        root = _referenced(reader, el.get("source"), el.get("sourceBase", "SSD"), comp, what)
    else:
        root = el.find("ssm:ParameterMapping", NS)
        if root is None:
            return {}
    if root.tag != q("ssm:ParameterMapping"):
        raise SystemDefinitionError(f"{what}: the parameter mapping is not an ssm:ParameterMapping")
    out: dict[str, tuple[str, ET.Element | None, bool]] = {}
    for entry in root.findall("ssm:MappingEntry", NS):
        if not entry.get("source") or not entry.get("target"):
            raise SystemDefinitionError(f"{what}: ssm:MappingEntry needs source and target")
        found = next((c for c in entry if local(c.tag) in TRANSFORMATIONS), None)
        suppress = parse_bool(entry.get("suppressUnitConversion", "false"), f"{what}: ssm:MappingEntry")
        out[entry.get("source")] = (entry.get("target"), found, suppress)
    return out


class _Bindings:
    """Collects (depth, order, instance, variable, value) from every binding, then applies them."""

    def __init__(self, reader: Reader, tree: Tree, system: System, parameter_links: dict[str, list[str]]) -> None:
        self.reader, self.tree, self.system, self.links = reader, tree, system, parameter_links
        self.entries: list[tuple[int, int, str, str, Value, str]] = []

    def add(self, owner: tuple[str, ...], is_component: bool, name: str, v: Value, what: str) -> None:
        depth, order = len(owner), len(self.entries)
        if is_component:
            self.entries.append((depth, order, self.tree.by_path[owner].flat, name, v, what))
            return
        s = self.tree.systems[owner]
        while True:       # descend while the name starts with an element of the system
            match = next((e for e in sorted([*s.components, *s.systems], key=len, reverse=True)
                          if name.startswith(e + ".")), None)
            if match is None:
                break
            rest = name[len(match) + 1:]
            if match in s.components:
                self.entries.append((depth, order, s.components[match].flat, rest, v, what))
                return
            s, name = s.systems[match], rest
        targets: list[str] = []
        if s.path == ():
            targets = self.links.get(name, [])
            if name in self.system.commands:
                targets = [self.system.commands[name]]
        if not targets:
            logger.warning("%s: parameter '%s' matches no variable of system %s; ignored (as SSP says)", what, name,
                           where(s.path))
        for target in targets:
            inst, var = target.split(".", 1)
            self.entries.append((depth, order, inst, var, v, what))

    def read(self, el: ET.Element, owner: tuple[str, ...], is_component: bool) -> None:
        comp = self.tree.by_path.get(owner) if is_component else None
        for i, b in enumerate(el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS)):
            what = f"SSP parameter binding {i + 1} of {where(owner)}"
            if b.get("type", SSV_TYPE) != SSV_TYPE:
                raise SystemDefinitionError(f"{what}: type {b.get('type')!r} is not supported (only {SSV_TYPE})")
            renames = mapping(self.reader, b, comp, what)
            prefix = b.get("prefix", "")
            for pset, own_units in parameter_sets(self.reader, b, comp, what):
                for p in pset.findall("ssv:Parameters/ssv:Parameter", NS):
                    name = prefix + (p.get("name") or "")
                    kind, value, unit = read_ssv_value(p, f"{what}: parameter '{name}'")
                    v = Value(kind, value, unit, own_units)
                    if name in renames:
                        target, found, suppress = renames[name]
                        v.convert_units = not suppress
                        if found is not None:
                            v = transform(found, v, f"{what}: mapping of '{name}'")
                        name = target
                    self.add(owner, is_component, name, v, what)

    def apply(self, ssd_units: Units) -> None:
        for _depth, _order, inst, var, v, what in sorted(self.entries, key=lambda e: (-e[0], e[1])):
            info = self.tree.components[inst].open().variables.get(var)
            value = convert_unit(v, info, f"{what}: parameter '{inst}.{var}'", ssd_units) if info else v.value
            self.system.components[inst].start[var] = python_value(value, info)


def apply_parameters(reader: Reader, tree: Tree, system: System, parameter_links: dict[str, list[str]],
                     ssd_units: Units) -> None:
    """Set the start values of ``system`` from every parameter binding of the SSD (module docstring)."""
    bindings = _Bindings(reader, tree, system, parameter_links)
    for s in tree.systems.values():
        bindings.read(s.element, s.path, False)
        for c in s.components.values():
            bindings.read(c.element, c.path, True)
    bindings.apply(ssd_units)


__all__ = ["Value", "transform", "convert_unit", "python_value", "parameter_sets", "mapping", "apply_parameters"]
