"""Import and export systems as SSP 1.0 (``.ssp`` archives or bare ``.ssd`` files).

Mapping between a `System` and the System Structure Description:

* each FMU instance is an ``ssd:Component`` (``type="application/x-fmu-sharedlibrary"``,
  ``source`` = path of the FMU, in an ``.ssp`` ``resources/<file>.fmu``); its start values are an
  inline ``ssv:ParameterSet`` in ``ssd:ParameterBindings`` (external ``.ssv`` sources are read too);
* connections between components are ``ssd:Connection`` elements;
* the controller port is the system's own connectors: measured signals are system outputs fed
  from a component output, commands are system inputs driving a component input;
* start and stop times are ``ssd:DefaultExperiment``; the step size, master algorithm,
  Gauss-Seidel order and recording list, which SSP 1.0 has no element for, are kept in an
  ``ssc:Annotation`` of type ``org.flexlink-cosim.master`` (other tools ignore it); on import an
  SSP 1.1 ``ssd:SimulationInformation/ssd:FixedStepMaster@stepSize`` is read when present.

Floats are written with ``repr`` so a round trip is exact; a system loaded from an exported SSP
runs bit-identically to the original (tested).
"""

from __future__ import annotations

import logging
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any

from cosim.errors import FmuFileError, SystemDefinitionError
from cosim.fmu_file import _escapes
from cosim.system import System, split_ref

logger = logging.getLogger(__name__)

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "flx": "https://github.com/flexlink-cosim/ssp-annotations",
}
ANNOTATION_TYPE = "org.flexlink-cosim.master"
FMU_TYPE = "application/x-fmu-sharedlibrary"

for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


def _q(tag: str) -> str:
    prefix, name = tag.split(":")
    return f"{{{NS[prefix]}}}{name}"


# -- export -----------------------------------------------------------------------------------------
#: cosim interface names <-> SSP 1.0 ssd:Component @implementation
_IMPLEMENTATION = {"co-simulation": "CoSimulation", "model-exchange": "ModelExchange"}


def _value_element(value: Any) -> ET.Element:
    if isinstance(value, bool):
        return ET.Element(_q("ssv:Boolean"), value="true" if value else "false")
    if isinstance(value, int):
        return ET.Element(_q("ssv:Integer"), value=str(value))
    if isinstance(value, float):
        return ET.Element(_q("ssv:Real"), value=repr(value))
    if isinstance(value, str):
        return ET.Element(_q("ssv:String"), value=value)
    raise SystemDefinitionError(f"cannot write start value {value!r} ({type(value).__name__}) to SSP")


def system_to_ssd(system: System, sources: dict[str, str]) -> ET.ElementTree:
    """The SSD tree of ``system``; ``sources`` maps instance name -> ``source`` attribute."""
    root = ET.Element(_q("ssd:SystemStructureDescription"), version="1.0", name=system.name)
    sysel = ET.SubElement(root, _q("ssd:System"), name=system.name)
    if system.description:
        sysel.set("description", system.description)
    if system.measured or system.commands:
        conns = ET.SubElement(sysel, _q("ssd:Connectors"))
        for sig in system.measured:
            c = ET.SubElement(conns, _q("ssd:Connector"), name=sig, kind="output")
            ET.SubElement(c, _q("ssc:Real"))
        for sig in system.commands:
            c = ET.SubElement(conns, _q("ssd:Connector"), name=sig, kind="input")
            ET.SubElement(c, _q("ssc:Real"))
    elements = ET.SubElement(sysel, _q("ssd:Elements"))
    used: dict[str, dict[str, str]] = {name: {} for name in system.components}
    for c in system.connections:
        for ref, kind in ((c.source, "output"), (c.target, "input")):
            inst, var = split_ref(ref, "connection")
            used.setdefault(inst, {})[var] = kind
    for ref in system.measured.values():
        inst, var = split_ref(ref, "measured")
        used.setdefault(inst, {})[var] = "output"
    for ref in system.commands.values():
        inst, var = split_ref(ref, "command")
        used.setdefault(inst, {})[var] = "input"
    for comp in system.components.values():
        el = ET.SubElement(elements, _q("ssd:Component"), name=comp.name, type=FMU_TYPE, source=sources[comp.name])
        if "interface" in comp.options:
            el.set("implementation", _IMPLEMENTATION[comp.options["interface"]])
        if used.get(comp.name):
            conns = ET.SubElement(el, _q("ssd:Connectors"))
            for var, kind in used[comp.name].items():
                ET.SubElement(conns, _q("ssd:Connector"), name=var, kind=kind)
        if comp.start:
            pb = ET.SubElement(ET.SubElement(el, _q("ssd:ParameterBindings")), _q("ssd:ParameterBinding"))
            pset = ET.SubElement(ET.SubElement(pb, _q("ssd:ParameterValues")), _q("ssv:ParameterSet"),
                                 version="1.0", name=f"{comp.name}-start")
            params = ET.SubElement(pset, _q("ssv:Parameters"))
            for name, value in comp.start.items():
                p = ET.SubElement(params, _q("ssv:Parameter"), name=name)
                p.append(_value_element(value))
    conns = ET.SubElement(sysel, _q("ssd:Connections"))
    for c in system.connections:
        si, sv = split_ref(c.source, "connection")
        ti, tv = split_ref(c.target, "connection")
        ET.SubElement(conns, _q("ssd:Connection"), startElement=si, startConnector=sv, endElement=ti, endConnector=tv)
    for sig, ref in system.measured.items():
        si, sv = split_ref(ref, "measured")
        ET.SubElement(conns, _q("ssd:Connection"), startElement=si, startConnector=sv, endConnector=sig)
    for sig, ref in system.commands.items():
        ti, tv = split_ref(ref, "command")
        ET.SubElement(conns, _q("ssd:Connection"), startConnector=sig, endElement=ti, endConnector=tv)
    s = system.settings
    ann = ET.SubElement(ET.SubElement(sysel, _q("ssd:Annotations")), _q("ssc:Annotation"), type=ANNOTATION_TYPE)
    master = ET.SubElement(ann, _q("flx:Master"), algorithm=s.algorithm, stepSize=repr(float(s.step_size)),
                           recordEvery=str(s.record_every))
    if s.order is not None:
        master.set("order", " ".join(s.order))
    law = getattr(system, "default_law", None)
    if law:
        master.set("law", law)
    if s.loops != "refuse":
        master.set("loops", s.loops)
        master.set("loopTolerance", repr(float(s.loop_tolerance)))
    for ref in system.recorded:
        ET.SubElement(master, _q("flx:Record"), variable=ref)
    for comp in system.components.values():
        options = {k: v for k, v in comp.options.items() if k != "interface"}
        if options:
            ET.SubElement(master, _q("flx:Instance"), name=comp.name,
                          **{k: v if isinstance(v, str) else repr(float(v)) for k, v in options.items()})
    ET.SubElement(root, _q("ssd:DefaultExperiment"), startTime=repr(float(s.start_time)), stopTime=repr(float(s.stop_time)))
    ET.indent(root)
    return ET.ElementTree(root)


def export_ssp(system: System, path: str | Path) -> Path:
    """Write ``system`` as an ``.ssp`` archive (SystemStructure.ssd + the FMUs under resources/).

    Built-in model names are resolved to their ``.fmu`` files, which are copied into the archive.
    """
    path = Path(path)
    sources: dict[str, str] = {}
    files: dict[str, Path] = {}
    for comp in system.components.values():
        fmu = system.resolve_fmu(comp)
        if not fmu.is_file():
            raise FmuFileError(f"instance '{comp.name}': FMU {fmu} does not exist; cannot export it")
        arcname = f"resources/{fmu.name}"
        if arcname in files and files[arcname].resolve() != fmu.resolve():
            arcname = f"resources/{comp.name}-{fmu.name}"
        files[arcname] = fmu
        sources[comp.name] = arcname
    tree = system_to_ssd(system, sources)
    tmp = path.with_name(f".{path.name}.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", ET.tostring(tree.getroot(), encoding="utf-8", xml_declaration=True))
        for arcname, fmu in files.items():
            zf.write(fmu, arcname)
    tmp.replace(path)
    return path


# -- import -----------------------------------------------------------------------------------------
def _read_value(el: ET.Element) -> Any:
    for child in el:
        tag = child.tag.split("}")[-1]
        v = child.get("value")
        if tag in ("Real", "Float64", "Float32"):
            return float(v)
        if tag in ("Integer", "Int32", "Int64", "Enumeration"):
            return int(v)
        if tag == "Boolean":
            return v.strip().lower() in ("true", "1")
        if tag == "String":
            return v
    raise SystemDefinitionError(f"SSP parameter {el.get('name')!r} has no supported value element")


def _parameter_sets(binding: ET.Element, base: Path) -> list[ET.Element]:
    sets = binding.findall("ssd:ParameterValues/ssv:ParameterSet", NS)
    src = binding.get("source")
    if src:
        ssv = (base / src)
        if not ssv.is_file():
            raise SystemDefinitionError(f"SSP parameter binding source {src!r} not found next to the SSD")
        sets.append(ET.parse(ssv).getroot())
    return sets


def ssd_to_system(ssd_file: Path, resource_dir: Path) -> System:
    """Build a `System` from an SSD file; component sources are resolved against ``resource_dir``."""
    try:
        root = ET.parse(ssd_file).getroot()
    except ET.ParseError as exc:
        raise SystemDefinitionError(f"{ssd_file} is not valid XML: {exc}") from exc
    if root.tag != _q("ssd:SystemStructureDescription"):
        raise SystemDefinitionError(f"{ssd_file} is not an SSP 1.0 SystemStructureDescription (root {root.tag})")
    sysel = root.find("ssd:System", NS)
    if sysel is None:
        raise SystemDefinitionError(f"{ssd_file} has no ssd:System")
    if sysel.find("ssd:Elements/ssd:System", NS) is not None:
        raise SystemDefinitionError(f"{ssd_file}: nested ssd:System elements are not supported; flatten the system")
    step = None
    fixed = sysel.find("ssd:SimulationInformation/ssd:FixedStepMaster", NS)
    if fixed is not None and fixed.get("stepSize"):
        step = float(fixed.get("stepSize"))
    exp = root.find("ssd:DefaultExperiment", NS)
    start = float(exp.get("startTime", 0.0)) if exp is not None else 0.0
    stop = float(exp.get("stopTime")) if exp is not None and exp.get("stopTime") else None
    master = None
    for ann in sysel.findall("ssd:Annotations/ssc:Annotation", NS):
        if ann.get("type") == ANNOTATION_TYPE:
            master = ann.find("flx:Master", NS)
    if master is not None and master.get("stepSize"):
        step = float(master.get("stepSize"))
    if step is None or stop is None:
        raise SystemDefinitionError(
            f"{ssd_file}: a fixed communication step (ssd:SimulationInformation/ssd:FixedStepMaster "
            f"@stepSize (SSP 1.1) or the {ANNOTATION_TYPE} annotation) and a stop time "
            "(ssd:DefaultExperiment @stopTime) are required"
        )
    algorithm = master.get("algorithm", "gauss-seidel") if master is not None else "gauss-seidel"
    order = master.get("order").split() if master is not None and master.get("order") else None
    every = int(master.get("recordEvery", 1)) if master is not None else 1
    loops = master.get("loops", "refuse") if master is not None else "refuse"
    tolerance = float(master.get("loopTolerance", 1e-10)) if master is not None else 1e-10
    system = System(root.get("name") or sysel.get("name") or ssd_file.stem, step, stop, start, algorithm, order,
                    every, base_dir=resource_dir, loops=loops, loop_tolerance=tolerance)
    instance_options: dict[str, dict[str, Any]] = {}
    if master is not None:
        for el in master.findall("flx:Instance", NS):
            instance_options[el.get("name")] = {k: (v if k in ("solver", "method") else float(v))
                                                for k, v in el.attrib.items() if k != "name"}
    system.description = sysel.get("description", "")
    if master is not None and master.get("law"):
        system.default_law = master.get("law")  # type: ignore[attr-defined]
    for comp in sysel.findall("ssd:Elements/ssd:Component", NS):
        ctype = comp.get("type", FMU_TYPE)
        if ctype != FMU_TYPE:
            raise SystemDefinitionError(f"SSP component '{comp.get('name')}' has type {ctype}; only FMUs are supported")
        source = comp.get("source")
        if not source or _escapes(source):
            raise SystemDefinitionError(f"SSP component '{comp.get('name')}' has an unusable source {source!r}")
        start: dict[str, Any] = {}
        for binding in comp.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            prefix = binding.get("prefix", "")
            for pset in _parameter_sets(binding, ssd_file.parent):
                for p in pset.findall("ssv:Parameters/ssv:Parameter", NS):
                    name = p.get("name")
                    if prefix and name.startswith(prefix):
                        name = name[len(prefix):]
                    start[name] = _read_value(p)
        options = dict(instance_options.get(comp.get("name"), {}))
        implementation = comp.get("implementation", "any")
        if implementation not in ("any", *_IMPLEMENTATION.values()):
            raise SystemDefinitionError(
                f"SSP component '{comp.get('name')}' asks for implementation {implementation!r}; this master runs "
                "CoSimulation and ModelExchange"
            )
        if implementation != "any":
            options["interface"] = {v: k for k, v in _IMPLEMENTATION.items()}[implementation]
        system.add_fmu(comp.get("name"), (resource_dir / source).as_posix(), start=start, **options)
    kinds = {c.get("name"): c.get("kind") for c in sysel.findall("ssd:Connectors/ssd:Connector", NS)}
    for c in sysel.findall("ssd:Connections/ssd:Connection", NS):
        se, sc, ee, ec = (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        if se and ee:
            system.connect(f"{se}.{sc}", f"{ee}.{ec}")
        elif se and not ee:
            if kinds.get(ec) not in ("output", None):
                raise SystemDefinitionError(f"SSP connection to system connector '{ec}' which is not an output")
            system.measure(ec, f"{se}.{sc}")
        elif ee and not se:
            if kinds.get(sc) not in ("input", "parameter", None):
                raise SystemDefinitionError(f"SSP connection from system connector '{sc}' which is not an input")
            system.command(sc, f"{ee}.{ec}")
        else:
            raise SystemDefinitionError("SSP connection between two system connectors is not supported")
        if c.find("ssc:LinearTransformation", NS) is not None or c.find("ssd:LinearTransformation", NS) is not None:
            raise SystemDefinitionError(
                f"SSP connection {se}.{sc} -> {ee}.{ec} has a transformation; transformations are not supported"
            )
    if master is not None:
        system.record(*[r.get("variable") for r in master.findall("flx:Record", NS)])
    return system


def load_ssp(path: str | Path, extract_to: str | Path | None = None, check: bool = True) -> System:
    """Load a system from an ``.ssp`` archive or a bare ``.ssd`` file.

    Parameters
    ----------
    path : path
        ``.ssp`` (zip with ``SystemStructure.ssd`` and the FMUs) or ``.ssd``.
    extract_to : path, optional
        Where to unpack an ``.ssp`` (default: a new temporary folder, kept for the system's life).
    check : bool
        Run `System.check`.
    """
    path = Path(path)
    if not path.is_file():
        raise SystemDefinitionError(f"SSP file {path} does not exist")
    if path.suffix.lower() == ".ssd":
        system = ssd_to_system(path, path.parent.resolve())
    else:
        try:
            with zipfile.ZipFile(path) as zf:
                names = zf.namelist()
                bad = [n for n in names if _escapes(n)]
                if bad:
                    raise FmuFileError(f"SSP archive {path} contains the unsafe member path {bad[0]!r} (zip-slip); refusing it")
                if "SystemStructure.ssd" not in names:
                    raise SystemDefinitionError(f"SSP archive {path} has no SystemStructure.ssd")
                folder = Path(extract_to) if extract_to else Path(tempfile.mkdtemp(prefix="flexlink-ssp-"))
                zf.extractall(folder)
        except zipfile.BadZipFile as exc:
            raise SystemDefinitionError(f"{path} is not a valid SSP (zip) archive: {exc}") from exc
        system = ssd_to_system(folder / "SystemStructure.ssd", folder.resolve())
    if check:
        system.check()
    return system


__all__ = ["export_ssp", "load_ssp", "system_to_ssd", "ssd_to_system"]
