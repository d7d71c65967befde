"""Read SSP 1.0 files (``.ssp`` archives or bare ``.ssd``) written by us or by other tools.

What is accepted (``docs/systems.md``, "Other formats"):

* **nested systems** (``ssd:System`` inside ``ssd:Elements``), flattened: component ``c`` of
  sub-system ``s`` becomes instance ``s_c`` (``separator``; the master's instance names cannot
  hold dots, ``instance.variable`` is split at the first dot); connections through the connectors
  of sub-systems are followed to the components at both ends;
* the **top-level system's connectors**: an output fed from a component is a measured signal, an
  input driving one component input is a controller command, a parameter connector passes its
  bound value to the variables it is connected to;
* **parameter bindings** on any system or component: inline ``ssv:ParameterSet`` or a ``.ssv``
  file (``sourceBase="component"``: a file inside the FMU), with ``prefix`` (prepended to every
  name, as the standard says), an **``.ssm`` parameter mapping** (inline or a file: renamed
  parameters, ``ssc:LinearTransformation``, Boolean/Integer/Enumeration mapping transformations,
  ``suppressUnitConversion``); names are hierarchical (``sub.comp.var`` at the top); when several
  levels set one parameter the highest level wins, within one level the later binding;
* **units** from ``ssc:Unit`` definitions (the SSD's ``ssd:Units``, a parameter set's
  ``ssv:Units``): a parameter value in another unit is converted to the FMU variable's unit
  (SI factors and offsets); a connector unit must be defined and agree with the FMU's;
* ``ssd:DefaultExperiment`` start/stop, the fixed step from our annotation, SSP 1.1
  ``ssd:FixedStepMaster@stepSize`` or libcosim's ``osp:FixedStepAlgorithm@baseStepSize``
  (or ``step_size`` / ``stop_time`` given to `load_ssp`), and our ``org.flexlink-cosim.master``
  annotation (master settings, recording, instance options, controller map, start values SSV 1.0
  cannot hold).

Refused, each with one line naming the element: signal dictionaries
(``ssd:SignalDictionaries``, ``ssd:SignalDictionaryReference``), TLM (OMSimulator's TLM buses and
connections), transformations on connections (the master does not transform signals), ``inout``
connectors, components that are not FMUs (nested ``.ssd``/``.ssp`` references), remote sources
(http), and bad input: a missing FMU in the archive, a dangling connection (unknown element or
connector), an unknown unit, a member path escaping the archive (zip-slip).
"""

from __future__ import annotations

import json
import logging
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any

from cosim.errors import FmuFileError, SystemDefinitionError
from cosim.fmu_file import _escapes
from cosim.ssp_common import ANNOTATION_TYPE, IMPLEMENTATION, NS, OSP_ANNOTATION_TYPE, parse_float, q
from cosim.ssp_parameters import apply_parameters
from cosim.ssp_structure import Reader, Tree, check_connectors, resolve_connections, unit_table
from cosim.system import System

logger = logging.getLogger(__name__)


def ssd_to_system(
    ssd_file: str | Path,
    resource_dir: str | Path,
    *,
    step_size: float | None = None,
    stop_time: float | None = None,
    separator: str = "_",
    in_archive: bool = False,
) -> System:
    """Build a `System` from an SSD file.

    Parameters
    ----------
    ssd_file : path
        ``SystemStructure.ssd`` (or any ``.ssd``).
    resource_dir : path
        Folder component and parameter sources are resolved against.
    step_size, stop_time : float, optional
        Communication step and stop time when the file gives none (or to override it).
    separator : str
        Joins the names of nested systems and their components into instance names.
    in_archive : bool
        The SSD comes from an extracted ``.ssp``: sources must stay inside it.

    Returns
    -------
    System

    Raises
    ------
    SystemDefinitionError, FmuFileError
        One line naming the element that is wrong or unsupported.
    """
    ssd_file = Path(ssd_file)
    if not separator or "." in separator:
        raise SystemDefinitionError(f"separator {separator!r}: give a non-empty string without dots")
    try:
        root = ET.parse(ssd_file).getroot()
    except ET.ParseError as exc:
        raise SystemDefinitionError(f"{ssd_file} is not valid XML: {exc}") from exc
    if root.tag != q("ssd:SystemStructureDescription"):
        raise SystemDefinitionError(f"{ssd_file} is not an SSP 1.0 SystemStructureDescription (root {root.tag})")
    if root.get("version") not in ("1.0", "1.1", None):
        logger.warning("%s: SSP version %s read as SSP 1.0", ssd_file, root.get("version"))
    sysel = root.find("ssd:System", NS)
    if sysel is None:
        raise SystemDefinitionError(f"{ssd_file} has no ssd:System")
    units = unit_table(root, "ssd:Units")
    reader = Reader(ssd_file, Path(resource_dir), in_archive, separator, units)
    reader.refuse_unsupported(root)
    tree = Tree(reader.system(sysel, ()))
    settings = _settings(root, sysel, ssd_file, step_size, stop_time)
    system = System(root.get("name") or sysel.get("name") or ssd_file.stem, base_dir=resource_dir,
                    **settings["system"])
    system.description = sysel.get("description", "")
    if settings["law"]:
        system.default_law = settings["law"]
    system.law_params = settings["law_params"]
    interfaces = {v: k for k, v in IMPLEMENTATION.items()}
    for comp in tree.components.values():
        options = dict(settings["instances"].get(comp.flat, {}))
        impl = comp.element.get("implementation", "any")
        if impl != "any":
            options["interface"] = interfaces[impl]
        system.add_fmu(comp.flat, comp.source.as_posix(), **options)
    links = resolve_connections(tree, system, units)
    apply_parameters(reader, tree, system, links, units)
    _annotation(settings["master"], system)
    check_connectors(tree, units)
    return system


def _annotation(master: ET.Element | None, system: System) -> None:
    """Our annotation: controller map (open-loop exports), recording, values SSV 1.0 cannot hold."""
    if master is not None:
        for el in master.findall("flx:Controller/flx:Measured", NS):
            system.measure(el.get("signal"), el.get("variable"))
        for el in master.findall("flx:Controller/flx:Command", NS):
            system.command(el.get("signal"), el.get("variable"))
        for el in master.findall("flx:Start", NS):
            try:
                value = json.loads(el.get("value"))
            except (TypeError, ValueError) as exc:
                raise SystemDefinitionError(f"flx:Start {el.get('instance')}.{el.get('variable')}: bad value") from exc
            if el.get("instance") not in system.components:
                raise SystemDefinitionError(f"flx:Start names an unknown instance {el.get('instance')!r}")
            system.components[el.get("instance")].start[el.get("variable")] = value
        system.record(*[r.get("variable") for r in master.findall("flx:Record", NS)])
    else:
        # another tool's file: record what the connections and the top-level outputs carry
        system.record(*dict.fromkeys([c.source for c in system.connections] + list(system.measured.values())))


def _settings(root: ET.Element, sysel: ET.Element, ssd_file: Path, step_size: float | None,
              stop_time: float | None) -> dict[str, Any]:
    step = None
    fixed = sysel.find("ssd:SimulationInformation/ssd:FixedStepMaster", NS)
    if fixed is not None and fixed.get("stepSize"):
        step = parse_float(fixed.get("stepSize"), "ssd:FixedStepMaster@stepSize")
    exp = root.find("ssd:DefaultExperiment", NS)
    start = parse_float(exp.get("startTime", "0"), "ssd:DefaultExperiment@startTime") if exp is not None else 0.0
    stop = (parse_float(exp.get("stopTime"), "ssd:DefaultExperiment@stopTime")
            if exp is not None and exp.get("stopTime") else None)
    if exp is not None and step is None:
        for ann in exp.findall("ssd:Annotations/ssc:Annotation", NS):
            if ann.get("type") == OSP_ANNOTATION_TYPE:
                algo = ann.find("osp:Algorithm/osp:FixedStepAlgorithm", NS)
                if algo is not None and algo.get("baseStepSize"):
                    step = parse_float(algo.get("baseStepSize"), "osp:FixedStepAlgorithm@baseStepSize")
    master = None
    for ann in sysel.findall("ssd:Annotations/ssc:Annotation", NS):
        if ann.get("type") == ANNOTATION_TYPE:
            master = ann.find("flx:Master", NS)
    if master is not None and master.get("stepSize"):
        step = parse_float(master.get("stepSize"), "flx:Master@stepSize")
    step = step_size if step_size is not None else step
    stop = stop_time if stop_time is not None else stop
    if step is None or stop is None:
        raise SystemDefinitionError(
            f"{ssd_file}: {'no fixed communication step' if step is None else 'no stop time'} (the file gives "
            f"{'none' if step is None else 'no ssd:DefaultExperiment@stopTime'}); pass "
            f"{'step_size' if step is None else 'stop_time'}= to load_ssp"
        )
    get = (lambda k, d: master.get(k, d)) if master is not None else (lambda k, d: d)
    instances: dict[str, dict[str, Any]] = {}
    if master is not None:
        for el in master.findall("flx:Instance", NS):
            instances[el.get("name")] = {k: (v if k in ("solver", "method", "interface") else float(v))
                                         for k, v in el.attrib.items() if k != "name"}
    return {
        "system": {
            "step_size": step, "stop_time": stop, "start_time": start,
            "algorithm": get("algorithm", "gauss-seidel"),
            "order": get("order", "").split() or None,
            "record_every": int(get("recordEvery", "1")),
            "loops": get("loops", "refuse"),
            "loop_tolerance": float(get("loopTolerance", "1e-10")),
        },
        "law": get("law", None),
        "law_params": _law_params(get("lawParams", None), ssd_file),
        "instances": instances,
        "master": master,
    }


def _law_params(text: str | None, ssd_file: Any) -> dict[str, Any]:
    """``flx:Master@lawParams``: the control law's settings as a JSON object."""
    if not text:
        return {}
    try:
        params = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SystemDefinitionError(f"{ssd_file}: flx:Master@lawParams is not JSON ({exc}); write a JSON object "
                                    "such as {\"dead_zone\": \"auto\"}") from None
    if not isinstance(params, dict):
        raise SystemDefinitionError(f"{ssd_file}: flx:Master@lawParams must be a JSON object, not {text!r}")
    return params


def load_ssp(
    path: str | Path,
    extract_to: str | Path | None = None,
    check: bool = True,
    *,
    step_size: float | None = None,
    stop_time: float | None = None,
    separator: str = "_",
) -> System:
    """Load a system from an ``.ssp`` archive or a bare ``.ssd`` file (ours or another tool's).

    Parameters
    ----------
    path : path
        ``.ssp`` (zip with ``SystemStructure.ssd``, FMUs and parameter files) or ``.ssd``.
    extract_to : path, optional
        Where to unpack an ``.ssp`` (default: a new temporary folder, kept for the system's life).
    check : bool
        Run `System.check`.
    step_size, stop_time : float, optional
        Communication step and stop time, for files that give none (or to override them).
    separator : str
        Joins nested system and component names into instance names (``sub`` + ``comp`` ->
        ``sub_comp``).

    Returns
    -------
    System

    Raises
    ------
    SystemDefinitionError, FmuFileError
        One line naming what is wrong or unsupported (see the module docstring).
    """
    path = Path(path)
    if not path.is_file():
        raise SystemDefinitionError(f"SSP file {path} does not exist")
    options = {"step_size": step_size, "stop_time": stop_time, "separator": separator}
    if path.suffix.lower() == ".ssd":
        system = ssd_to_system(path, path.parent.resolve(), **options)
    else:
        try:
            with zipfile.ZipFile(path) as zf:
                names = zf.namelist()
                bad = [n for n in names if _escapes(n)]
                if bad:
                    raise FmuFileError(
                        f"SSP archive {path} contains the unsafe member path {bad[0]!r} (zip-slip); refusing it"
                    )
                if "SystemStructure.ssd" not in names:
                    raise SystemDefinitionError(f"SSP archive {path} has no SystemStructure.ssd")
                folder = Path(extract_to) if extract_to else Path(tempfile.mkdtemp(prefix="flexlink-ssp-"))
                zf.extractall(folder)
        except zipfile.BadZipFile as exc:
            raise SystemDefinitionError(f"{path} is not a valid SSP (zip) archive: {exc}") from exc
        system = ssd_to_system(folder / "SystemStructure.ssd", folder.resolve(), in_archive=True, **options)
    if check:
        system.check()
    return system


__all__ = ["load_ssp", "ssd_to_system"]
