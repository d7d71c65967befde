"""The structure of an SSD as `cosim.ssp_import` reads it: systems, components, connectors, and the
connections followed through the connectors of nested systems.

A `Tree` holds every ``ssd:System`` (by path: ``()`` is the top level, ``("ctrl",)`` a sub-system)
and every FMU component (by path and by its flat instance name, the path joined with the
separator). `resolve_connections` turns the ``ssd:Connection`` elements of all levels into the
flat system's connections, measured signals and commands.
"""

from __future__ import annotations

import logging
import urllib.parse
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from cosim.errors import FmuFileError, SystemDefinitionError
from cosim.fmi_types import TYPES
from cosim.fmu_file import FmuFile, _escapes
from cosim.ssp_common import BASE_UNITS, FMU_TYPE, IMPLEMENTATION, NS, local, parse_float, parse_int, prefixed
from cosim.system import System

logger = logging.getLogger(__name__)

CONNECTOR_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")
TRANSFORMATIONS = ("LinearTransformation", "BooleanMappingTransformation", "IntegerMappingTransformation",
                   "EnumerationMappingTransformation")

Path_ = tuple[str, ...]
Node = tuple[Path_, str]        # (path of the element that declares the connector, connector name)
Units = dict[str, dict[str, float]]


@dataclass
class Connector:
    """One ``ssd:Connector``: its owner's path, name, kind, ``ssc:`` type and unit."""

    owner: Path_
    name: str
    kind: str
    type: str | None
    unit: str | None


@dataclass
class ComponentNode:
    """One FMU component: path, flat instance name, element, FMU file, connectors."""

    path: Path_
    flat: str
    element: ET.Element
    source: Path
    connectors: dict[str, Connector] = field(default_factory=dict)
    fmu: FmuFile | None = None

    def open(self) -> FmuFile:
        """The checked FMU file (opened once)."""
        if self.fmu is None:
            try:
                self.fmu = FmuFile.open(self.source)
            except FmuFileError as exc:
                raise FmuFileError(f"SSP component '{'.'.join(self.path)}': {exc}") from exc
        return self.fmu


@dataclass
class SystemNode:
    """One ``ssd:System``: path, element, its own connectors, its components and sub-systems."""

    path: Path_
    element: ET.Element
    connectors: dict[str, Connector] = field(default_factory=dict)
    components: dict[str, ComponentNode] = field(default_factory=dict)
    systems: dict[str, "SystemNode"] = field(default_factory=dict)


def where(path: Path_) -> str:
    """A path for messages."""
    return ".".join(path) if path else "<top-level system>"


def unit_table(parent: ET.Element | None, tag: str) -> Units:
    """``{unit name: {"kg": 1, ..., "factor": f, "offset": o}}`` of the ``ssc:Unit`` elements under ``tag``."""
    units: Units = {}
    if parent is None:
        return units
    for u in parent.findall(f"{tag}/ssc:Unit", NS):
        name = u.get("name")
        bu = u.find("ssc:BaseUnit", NS)
        base: dict[str, float] = {"factor": 1.0, "offset": 0.0}
        if bu is not None:
            for key in BASE_UNITS:
                if bu.get(key):
                    base[key] = float(parse_int(bu.get(key), f"ssc:Unit '{name}' {key}"))
            base["factor"] = parse_float(bu.get("factor", "1"), f"ssc:Unit '{name}' factor")
            base["offset"] = parse_float(bu.get("offset", "0"), f"ssc:Unit '{name}' offset")
        units[name] = {k: v for k, v in base.items() if v or k in ("factor", "offset")}
    return units


def dimensions(base: dict[str, float]) -> dict[str, float]:
    """The SI exponents of a unit (factor and offset left out)."""
    return {k: base[k] for k in BASE_UNITS if base.get(k)}


class Reader:
    """Reads the systems and components of one SSD (and resolves the files it references).

    Parameters
    ----------
    ssd_file : Path
    base : Path
        Folder sources are resolved against.
    in_archive : bool
        The SSD comes from an extracted ``.ssp``: sources must stay inside it.
    separator : str
        Joins nested names into instance names.
    units : dict
        The SSD's ``ssd:Units``.
    """

    def __init__(self, ssd_file: Path, base: Path, in_archive: bool, separator: str, units: Units) -> None:
        self.ssd_file = ssd_file
        self.base = base
        self.in_archive = in_archive
        self.separator = separator
        self.units = units
        self.flat_names: dict[str, Path_] = {}

    # -- file access -----------------------------------------------------------------------
    def resolve(self, source: str, what: str) -> Path:
        """A ``source`` URI of the SSD as a local path (refusing remote and escaping references)."""
        parsed = urllib.parse.urlparse(source)
        if parsed.scheme in ("http", "https"):
            raise SystemDefinitionError(f"{what}: source {source!r} is remote; this master reads local files only")
        if parsed.scheme == "file":
            if self.in_archive:
                raise SystemDefinitionError(f"{what}: source {source!r} is an absolute file URI inside an SSP archive")
            return Path(urllib.parse.unquote(parsed.path))
        if parsed.scheme and len(parsed.scheme) > 1:
            raise SystemDefinitionError(f"{what}: source {source!r} has an unsupported URI scheme '{parsed.scheme}'")
        text = urllib.parse.unquote(source)
        if self.in_archive and _escapes(text[2:] if text.startswith("./") else text):
            raise FmuFileError(f"{what}: source {source!r} points outside the SSP archive (zip-slip); refusing it")
        path = Path(text)
        return path if path.is_absolute() else self.base / path

    def xml(self, path: Path, what: str) -> ET.Element:
        """The root element of a referenced XML file."""
        if not path.is_file():
            raise SystemDefinitionError(f"{what}: file {path.name!r} not found ({path})")
        try:
            return ET.parse(path).getroot()
        except ET.ParseError as exc:
            raise SystemDefinitionError(f"{what}: {path.name} is not valid XML: {exc}") from exc

    # -- structure ----------------------------------------------------------------------------
    def refuse_unsupported(self, root: ET.Element) -> None:
        """Refuse signal dictionaries and TLM anywhere in the file, naming the element and where it is."""
        parents = {child: parent for parent in root.iter() for child in parent}

        def place(node: ET.Element | None) -> str:
            names = []
            while node is not None:
                if local(node.tag) in ("System", "Component") and node.get("name"):
                    names.append(f"{local(node.tag).lower()} '{node.get('name')}'")
                node = parents.get(node)
            return " in " + ", ".join(names) if names else ""

        for node in root.iter():
            name = local(node.tag)
            if name in ("SignalDictionaries", "SignalDictionaryReference", "SignalDictionary"):
                raise SystemDefinitionError(
                    f"SSP {self.ssd_file.name}: {prefixed(node.tag)}{place(node)} (signal dictionaries) is not "
                    "supported; connect the signals with ssd:Connection elements"
                )
            if "tlm" in name.lower() or (node.get("type") or "").lower() == "tlm":
                raise SystemDefinitionError(
                    f"SSP {self.ssd_file.name}: {prefixed(node.tag)}{place(node)} (TLM, transmission-line "
                    "modelling) is not supported; this master couples FMUs by signal connections"
                )

    def connectors(self, el: ET.Element, owner: Path_) -> dict[str, Connector]:
        """The ``ssd:Connectors`` of a system or component."""
        out: dict[str, Connector] = {}
        for c in el.findall("ssd:Connectors/ssd:Connector", NS):
            name, kind = c.get("name"), c.get("kind")
            what = f"SSP connector '{name}' of {where(owner)}"
            if not name or not kind:
                raise SystemDefinitionError(f"{what}: ssd:Connector needs a name and a kind")
            if kind == "inout":
                raise SystemDefinitionError(f"{what}: kind 'inout' is not supported (use input and output connectors)")
            ctype = unit = None
            for child in c:
                if child.tag.startswith(f"{{{NS['ssc']}}}") and local(child.tag) in CONNECTOR_TYPES:
                    ctype, unit = local(child.tag), child.get("unit")
            if unit is not None and unit not in self.units:
                defined = f"; defined: {', '.join(self.units)}" if self.units else ""
                raise SystemDefinitionError(f"{what}: unknown unit '{unit}' (not defined in the SSD's ssd:Units{defined})")
            out[name] = Connector(owner, name, kind, ctype, unit)
        return out

    def system(self, el: ET.Element, path: Path_) -> SystemNode:
        """An ``ssd:System`` and everything below it."""
        node = SystemNode(path, el, self.connectors(el, path))
        elements = el.find("ssd:Elements", NS)
        for child in elements if elements is not None else []:
            tag, name = local(child.tag), child.get("name")
            if not name:
                raise SystemDefinitionError(f"SSP system {where(path)}: {prefixed(child.tag)} without a name")
            if name in node.components or name in node.systems:
                raise SystemDefinitionError(f"SSP system {where(path)}: two elements are named '{name}'")
            if tag == "System":
                node.systems[name] = self.system(child, (*path, name))
            elif tag == "Component":
                node.components[name] = self.component(child, (*path, name))
            else:
                raise SystemDefinitionError(f"SSP system {where(path)}: element {prefixed(child.tag)} is not supported")
        return node

    def component(self, el: ET.Element, path: Path_) -> ComponentNode:
        """An FMU ``ssd:Component`` (its FMU must exist)."""
        what = f"SSP component '{'.'.join(path)}'"
        ctype = el.get("type", FMU_TYPE)
        if ctype != FMU_TYPE:
            raise SystemDefinitionError(
                f"{what} has type {ctype}; only FMUs ({FMU_TYPE}) are supported (inline a referenced "
                "SSD/SSP as an ssd:System)"
            )
        source = el.get("source")
        if not source:
            raise SystemDefinitionError(f"{what} has no source")
        fmu_path = self.resolve(source, what)
        if not fmu_path.is_file():
            folder = fmu_path.parent
            present = sorted(p.name for p in folder.glob("*.fmu")) if folder.is_dir() else []
            place = "the SSP archive" if self.in_archive else str(folder)
            listed = f" (FMUs present: {', '.join(present)})" if present else ""
            raise FmuFileError(f"{what}: its FMU {source!r} is missing from {place}{listed}")
        flat = self.separator.join(path)
        if flat in self.flat_names:
            raise SystemDefinitionError(
                f"SSP components '{'.'.join(self.flat_names[flat])}' and '{'.'.join(path)}' both flatten to "
                f"instance '{flat}'; load with another separator"
            )
        self.flat_names[flat] = path
        impl = el.get("implementation", "any")
        if impl not in ("any", *IMPLEMENTATION.values()):
            raise SystemDefinitionError(
                f"{what} asks for implementation {impl!r}; this master runs CoSimulation and ModelExchange"
            )
        return ComponentNode(path, flat, el, fmu_path, self.connectors(el, path))


class Tree:
    """Every system and component of an SSD, reachable by path and by flat name."""

    def __init__(self, top: SystemNode) -> None:
        self.top = top
        self.systems: dict[Path_, SystemNode] = {}
        self.components: dict[str, ComponentNode] = {}
        self._collect(top)
        self.by_path = {c.path: c for c in self.components.values()}

    def _collect(self, s: SystemNode) -> None:
        self.systems[s.path] = s
        for c in s.components.values():
            self.components[c.flat] = c
        for sub in s.systems.values():
            self._collect(sub)

    def declared(self, owner: Path_) -> dict[str, Connector] | None:
        """The connectors of the element at ``owner`` (None: no such element)."""
        if owner in self.by_path:
            return self.by_path[owner].connectors
        if owner in self.systems:
            return self.systems[owner].connectors
        return None

    def ref(self, node: Node) -> str:
        """``instance.variable`` of a component connector."""
        return f"{self.by_path[node[0]].flat}.{node[1]}"


def _links(tree: Tree, units: Units) -> list[tuple[Node, Node]]:
    """Every ``ssd:Connection`` as (start node, end node), in document order, checked."""
    hops: list[tuple[Node, Node]] = []
    for s in tree.systems.values():
        for c in s.element.findall("ssd:Connections/ssd:Connection", NS):
            what = (f"SSP connection {c.get('startElement') or '<system>'}.{c.get('startConnector')} -> "
                    f"{c.get('endElement') or '<system>'}.{c.get('endConnector')} in system {where(s.path)}")
            ends: list[Node] = []
            for side in ("start", "end"):
                elname, cname = c.get(f"{side}Element"), c.get(f"{side}Connector")
                if not cname:
                    raise SystemDefinitionError(f"{what}: no {side}Connector")
                owner = (*s.path, elname) if elname else s.path
                declared = tree.declared(owner)
                if declared is None:
                    raise SystemDefinitionError(f"{what}: dangling connection, no element '{elname}' in the system")
                if cname not in declared:
                    raise SystemDefinitionError(
                        f"{what}: dangling connection, '{elname or where(s.path)}' declares no connector '{cname}'"
                    )
                ends.append((owner, cname))
            for child in c:
                if local(child.tag) in TRANSFORMATIONS:
                    raise SystemDefinitionError(f"{what}: {prefixed(child.tag)} on a connection is not supported "
                                                "(the master does not transform signals)")
            _check_link_units(tree, ends, units, what)
            hops.append((ends[0], ends[1]))
    return hops


def resolve_connections(tree: Tree, system: System, units: Units) -> dict[str, list[str]]:
    """Add the flat connections, measured signals and commands to ``system``.

    A link starts at a component output or at a top-level input or parameter connector and is
    followed through sub-system connectors to component connectors or top-level outputs.

    Returns
    -------
    dict of str to list of str
        Top-level parameter connector -> the ``instance.variable`` it parameterizes.
    """
    hops = _links(tree, units)
    edges: dict[Node, list[Node]] = {}
    for start, end in hops:
        edges.setdefault(start, []).append(end)

    def leaf(node: Node) -> bool:
        return node[0] in tree.by_path or node[0] == ()

    def onward(node: Node, seen: frozenset[Node]) -> list[Node]:
        if leaf(node):
            return [node]
        out: list[Node] = []
        for nxt in edges.get(node, []):
            if nxt in seen:
                raise SystemDefinitionError(f"SSP connections run in a cycle through system connector '{nxt[1]}'")
            out.extend(onward(nxt, seen | {nxt}))
        if not out:
            logger.warning("SSP: system connector %s.%s leads nowhere; its connection is ignored",
                           ".".join(node[0]), node[1])
        return out

    fed: dict[str, str] = {}
    parameter_links: dict[str, list[str]] = {}
    for node, first in hops:
        owner, cname = node
        if owner in tree.by_path:
            kind = tree.by_path[owner].connectors[cname].kind
            if kind not in ("output", "calculatedParameter"):
                logger.warning("SSP: connection from %s (a %s) ignored; connections start at outputs",
                               tree.ref(node), kind)
                continue
        elif owner == ():
            kind = tree.top.connectors[cname].kind
            if kind == "output":
                continue
        else:
            continue        # starts at a sub-system connector: followed from its own source
        for target_node in onward(first, frozenset({first})):
            if target_node[0] == ():
                if owner == ():
                    raise SystemDefinitionError(f"SSP: system connector '{cname}' is connected straight to "
                                                f"system connector '{target_node[1]}'; put a component in between")
                system.measure(target_node[1], tree.ref(node))
                continue
            target = tree.ref(target_node)
            if owner == () and kind == "parameter":
                parameter_links.setdefault(cname, []).append(target)
                continue
            source = tree.ref(node) if owner else f"system connector '{cname}'"
            if target in fed:
                raise SystemDefinitionError(f"SSP: input '{target}' is fed twice (from {fed[target]} and {source})")
            fed[target] = source
            if owner == ():
                system.command(cname, target)
            else:
                system.connect(tree.ref(node), target)
    return parameter_links


def _check_link_units(tree: Tree, ends: list[Node], units: Units, what: str) -> None:
    found = [u for u in (tree.declared(owner)[name].unit for owner, name in ends) if u]   # type: ignore[index]
    if len(found) == 2 and found[0] != found[1]:
        a, b = units[found[0]], units[found[1]]
        if dimensions(a) != dimensions(b) or a["factor"] != b["factor"] or a["offset"] != b["offset"]:
            raise SystemDefinitionError(
                f"{what}: connects unit '{found[0]}' to '{found[1]}', which needs a conversion; this master does "
                "not convert signals"
            )


def check_connectors(tree: Tree, units: Units) -> None:
    """Every component connector names a variable of its FMU, of the declared type and unit."""
    for comp in tree.components.values():
        if not comp.connectors:
            continue
        fmu = comp.open()
        for c in comp.connectors.values():
            info = fmu.variables.get(c.name) or fmu.variables.get(c.name.split("[")[0])
            what = f"SSP connector '{c.name}' of component '{'.'.join(comp.path)}'"
            if info is None:
                raise SystemDefinitionError(f"{what}: the FMU {comp.source.name} has no such variable")
            if c.type:
                kind = TYPES[info.type].kind if info.type in TYPES else ""
                ok = {"Real": kind == "float", "Integer": kind == "int" and info.type != "Enumeration",
                      "Boolean": kind == "bool", "String": kind == "string", "Binary": kind == "binary",
                      "Enumeration": info.type in ("Enumeration", "Int32")}[c.type]
                if not ok:
                    raise SystemDefinitionError(f"{what} is ssc:{c.type} but the FMU variable is {info.type}")
            if c.unit and info.base_unit is not None and c.unit != info.unit:
                mine = units[c.unit]
                if dimensions(mine) != dimensions(info.base_unit) or mine["factor"] != info.base_unit["factor"]:
                    raise SystemDefinitionError(
                        f"{what} is in '{c.unit}' but the FMU variable is in '{info.unit}'; this master does "
                        "not convert signals"
                    )


__all__ = ["Connector", "ComponentNode", "SystemNode", "Reader", "Tree", "resolve_connections", "check_connectors",
           "unit_table", "dimensions", "where", "TRANSFORMATIONS", "CONNECTOR_TYPES"]
