"""Write a `cosim.system.System` as an SSP 1.0 archive that libcosim, ecos and fmpy.ssp run.

What the archive holds (``docs/systems.md``, "Other formats", says the same for users):

* ``SystemStructure.ssd`` (valid against the SSP 1.0 schema): one ``ssd:Component`` per FMU
  instance (``source="resources/<file>.fmu"``), each with *typed* connectors (``ssc:Real`` with a
  ``unit`` defined in ``ssd:Units`` from the FMU's own unit definitions, ``ssc:Integer``,
  ``ssc:Boolean``, ``ssc:String``, ``ssc:Enumeration`` ...) for every variable a connection or the
  controller uses, and the connections;
* the start values twice, with the same values: once as **one system-level parameter set**
  ``resources/<system>.ssv`` (names ``instance.variable``) bound on the ``ssd:System`` (the SSP way;
  pass it to ``fmpy.ssp.simulate_ssp(parameter_set=...)``), and once **inline per component**
  (bare variable names), which is what libcosim (first set of each component) and ecos (the sets
  named at ``init``: `PARAMETER_SET_NAME`) apply: neither reads system-level bindings;
* the controller signals, in one of two clearly separate forms:

  - default (``open_loop=False``): the system's own connectors (measured signals = system
    outputs, commands = system inputs) linked the SSP way, with the system end of each link
    written without ``startElement``/``endElement``. fmpy.ssp and our `cosim.ssp.load_ssp` run
    it (fmpy drives the commands with ``simulate_ssp(input=...)``); libcosim and ecos refuse it,
    they have no system connectors;
  - ``open_loop=True``: no system connectors and no links to them, so tools without a
    controller load and run it; the commanded inputs keep their start values (``commands``
    sets them, e.g. ``{"q1": 0.6}``) and the controller's signal map travels in our
    annotation only, so `load_ssp` still gives back the closed-loop system;

* the master settings SSP 1.0 has no element for (step size, algorithm, Gauss-Seidel order,
  recording, instance options, start values SSV 1.0 cannot hold: arrays and 64-bit integers) in
  an ``ssc:Annotation`` of type ``org.flexlink-cosim.master``; the step size also as libcosim's
  ``com.opensimulationplatform`` annotation (``osp:FixedStepAlgorithm@baseStepSize``).

Floats are written with ``repr`` so a round trip is exact.
"""

from __future__ import annotations

import json
import logging
import re
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any

from cosim.errors import FmuFileError, SystemDefinitionError
from cosim.fmu_file import VariableInfo
from cosim.ssp_common import (
    ANNOTATION_TYPE,
    BASE_UNITS,
    FMU_TYPE,
    IMPLEMENTATION,
    OSP_ANNOTATION_TYPE,
    PARAMETER_SET_NAME,
    connector_type_tag,
    float_text,
    q,
    ssv_value,
)
from cosim.system import CheckedSystem, System, split_ref

logger = logging.getLogger(__name__)


def _json_value(value: Any) -> str:
    """A start value SSV 1.0 cannot hold, as JSON (bytes as hex)."""
    if isinstance(value, (bytes, bytearray)):
        return json.dumps(bytes(value).hex())
    return json.dumps(value)


class _Writer:
    """Builds the SSD and the parameter set of one system (see the module docstring)."""

    def __init__(self, system: System, checked: CheckedSystem, sources: dict[str, str], open_loop: bool,
                 commands: dict[str, float], parameters_source: str | None, inline: bool) -> None:
        self.system = system
        self.checked = checked
        self.sources = sources
        self.open_loop = open_loop
        self.commands = commands
        self.parameters_source = parameters_source
        self.inline = inline
        self.units: dict[str, dict[str, float]] = {}
        self.enumerations: dict[str, tuple[tuple[str, int], ...]] = {}
        #: start values SSV 1.0 cannot hold: (instance, variable, value)
        self.extra_starts: list[tuple[str, str, Any]] = []

    # -- helpers ---------------------------------------------------------------------------
    def info(self, ref: str, what: str) -> VariableInfo:
        return self.checked.signal(ref, what).info

    def _unit(self, info: VariableInfo) -> str | None:
        """The unit name to write on a connector (registered in ssd:Units), None when unknown."""
        if not info.unit or info.base_unit is None:
            return None
        known = self.units.get(info.unit)
        if known is None:
            self.units[info.unit] = info.base_unit
        elif known != info.base_unit:
            logger.warning("unit '%s' is defined differently by two FMUs; connectors of %s are written without it",
                           info.unit, info.name)
            return None
        return info.unit

    def _type_element(self, parent: ET.Element, info: VariableInfo) -> None:
        tag = connector_type_tag(info.type)
        if not tag:
            raise SystemDefinitionError(f"variable '{info.name}' of type {info.type} cannot be an SSP connector")
        el = ET.SubElement(parent, q(f"ssc:{tag}"))
        if tag == "Real":
            unit = self._unit(info)
            if unit:
                el.set("unit", unit)
        elif tag == "Enumeration":
            name = info.declared_type or f"{info.name}Type"
            el.set("name", name)
            self.enumerations.setdefault(name, tuple(info.enum_items or ()))

    def _connector(self, parent: ET.Element, name: str, kind: str, info: VariableInfo) -> None:
        c = ET.SubElement(parent, q("ssd:Connector"), name=name, kind=kind)
        self._type_element(c, info)

    def start_values(self) -> dict[str, dict[str, tuple[Any, VariableInfo]]]:
        """Start values per instance (the system's own, plus held commands in open-loop form)."""
        out: dict[str, dict[str, tuple[Any, VariableInfo]]] = {}
        for comp in self.system.components.values():
            table = out.setdefault(comp.name, {})
            for name, value in comp.start.items():
                table[name] = (value, self.checked.files[comp.name].variables[name])
        for sig, value in self.commands.items():
            inst, var = split_ref(self.system.commands[sig], "command")
            out.setdefault(inst, {})[var] = (float(value), self.checked.files[inst].variables[var])
        return out

    @staticmethod
    def parameter(parent: ET.Element, name: str, value: Any, info: VariableInfo) -> bool:
        """Add one ``ssv:Parameter``; False when SSV 1.0 cannot hold the value."""
        el = ssv_value(value, info.type, info.enum_items, info.declared_type)
        if el is None:
            return False
        p = ET.SubElement(parent, q("ssv:Parameter"), name=name)
        p.append(el)
        return True

    # -- the two documents ------------------------------------------------------------------
    def parameter_set(self, starts: dict[str, dict[str, tuple[Any, VariableInfo]]], prefixed: bool,
                      only: str | None = None) -> ET.Element:
        pset = ET.Element(q("ssv:ParameterSet"), version="1.0", name=PARAMETER_SET_NAME)
        params = ET.SubElement(pset, q("ssv:Parameters"))
        for inst, table in starts.items():
            if only is not None and inst != only:
                continue
            for var, (value, info) in table.items():
                name = f"{inst}.{var}" if prefixed else var
                if not self.parameter(params, name, value, info) and prefixed:
                    self.extra_starts.append((inst, var, value))
        return pset

    def ssd(self) -> tuple[ET.Element, ET.Element]:
        system = self.system
        starts = self.start_values()
        ssv = self.parameter_set(starts, prefixed=True)
        root = ET.Element(q("ssd:SystemStructureDescription"), version="1.0", name=system.name,
                          generationTool="flexlink-cosim")
        sysel = ET.SubElement(root, q("ssd:System"), name=system.name)
        if system.description:
            sysel.set("description", system.description)
        if not self.open_loop and (system.measured or system.commands):
            conns = ET.SubElement(sysel, q("ssd:Connectors"))
            for sig, ref in system.measured.items():
                self._connector(conns, sig, "output", self.info(ref, f"measured signal '{sig}'"))
            for sig, ref in system.commands.items():
                self._connector(conns, sig, "input", self.info(ref, f"command '{sig}'"))
        if self.parameters_source:
            bindings = ET.SubElement(sysel, q("ssd:ParameterBindings"))
            ET.SubElement(bindings, q("ssd:ParameterBinding"), source=self.parameters_source)
        used: dict[str, dict[str, str]] = {name: {} for name in system.components}
        for c in system.connections:
            for ref, kind in ((c.source, "output"), (c.target, "input")):
                inst, var = split_ref(ref, "connection")
                used[inst][var] = kind
        # measured and recorded outputs are connectors in both forms (fmpy.ssp reports only connectors)
        for ref in [*system.measured.values(), *system.recorded]:
            inst, var = split_ref(ref, "recorded")
            if self.info(ref, "recorded variable").causality == "output":
                used[inst].setdefault(var, "output")
        if not self.open_loop:
            for ref in system.commands.values():
                inst, var = split_ref(ref, "command")
                used[inst][var] = "input"
        elements = ET.SubElement(sysel, q("ssd:Elements"))
        for comp in system.components.values():
            el = ET.SubElement(elements, q("ssd:Component"), name=comp.name, type=FMU_TYPE,
                               source=self.sources[comp.name])
            if "interface" in comp.options:
                el.set("implementation", IMPLEMENTATION[comp.options["interface"]])
            if used[comp.name]:
                conns = ET.SubElement(el, q("ssd:Connectors"))
                for var, kind in used[comp.name].items():
                    self._connector(conns, var, kind, self.info(f"{comp.name}.{var}", "connector"))
            if self.inline and starts.get(comp.name):
                pset = self.parameter_set(starts, prefixed=False, only=comp.name)
                if len(pset[0]):
                    pb = ET.SubElement(ET.SubElement(el, q("ssd:ParameterBindings")), q("ssd:ParameterBinding"))
                    ET.SubElement(pb, q("ssd:ParameterValues")).append(pset)
        conns = ET.SubElement(sysel, q("ssd:Connections"))
        for c in system.connections:
            si, sv = split_ref(c.source, "connection")
            ti, tv = split_ref(c.target, "connection")
            ET.SubElement(conns, q("ssd:Connection"), startElement=si, startConnector=sv, endElement=ti,
                          endConnector=tv)
        if not self.open_loop:
            for sig, ref in system.measured.items():
                si, sv = split_ref(ref, "measured")
                ET.SubElement(conns, q("ssd:Connection"), startElement=si, startConnector=sv, endConnector=sig)
            for sig, ref in system.commands.items():
                ti, tv = split_ref(ref, "command")
                ET.SubElement(conns, q("ssd:Connection"), startConnector=sig, endElement=ti, endConnector=tv)
        if not len(conns):
            sysel.remove(conns)
        self._annotation(sysel)
        if self.enumerations:
            enums = ET.SubElement(root, q("ssd:Enumerations"))
            for name, items in self.enumerations.items():
                e = ET.SubElement(enums, q("ssc:Enumeration"), name=name)
                for item, value in items:
                    ET.SubElement(e, q("ssc:Item"), name=item, value=str(value))
        if self.units:
            units = ET.SubElement(root, q("ssd:Units"))
            for name, base in self.units.items():
                u = ET.SubElement(units, q("ssc:Unit"), name=name)
                bu = ET.SubElement(u, q("ssc:BaseUnit"))
                for key in BASE_UNITS:
                    if base.get(key):
                        bu.set(key, str(int(base[key])))
                if base.get("factor", 1.0) != 1.0:
                    bu.set("factor", float_text(base["factor"]))
                if base.get("offset", 0.0) != 0.0:
                    bu.set("offset", float_text(base["offset"]))
        s = system.settings
        exp = ET.SubElement(root, q("ssd:DefaultExperiment"), startTime=float_text(s.start_time),
                            stopTime=float_text(s.stop_time))
        osp = ET.SubElement(ET.SubElement(exp, q("ssd:Annotations")), q("ssc:Annotation"), type=OSP_ANNOTATION_TYPE)
        ET.SubElement(ET.SubElement(osp, q("osp:Algorithm")), q("osp:FixedStepAlgorithm"),
                      baseStepSize=float_text(s.step_size))
        ET.indent(root)
        ET.indent(ssv)
        return root, ssv

    def _annotation(self, sysel: ET.Element) -> None:
        system, s = self.system, self.system.settings
        ann = ET.SubElement(ET.SubElement(sysel, q("ssd:Annotations")), q("ssc:Annotation"), type=ANNOTATION_TYPE)
        master = ET.SubElement(ann, q("flx:Master"), algorithm=s.algorithm, stepSize=float_text(s.step_size),
                               recordEvery=str(s.record_every))
        if s.order is not None:
            master.set("order", " ".join(s.order))
        law = system.default_law
        if law:
            master.set("law", law)
        if system.law_params:
            master.set("lawParams", json.dumps(system.law_params, sort_keys=True))
        if s.loops != "refuse":
            master.set("loops", s.loops)
            master.set("loopTolerance", float_text(s.loop_tolerance))
        if self.open_loop and (system.measured or system.commands):
            ctrl = ET.SubElement(master, q("flx:Controller"))
            for sig, ref in system.measured.items():
                ET.SubElement(ctrl, q("flx:Measured"), signal=sig, variable=ref)
            for sig, ref in system.commands.items():
                ET.SubElement(ctrl, q("flx:Command"), signal=sig, variable=ref)
        for ref in system.recorded:
            ET.SubElement(master, q("flx:Record"), variable=ref)
        for comp in system.components.values():
            options = {k: v for k, v in comp.options.items() if k != "interface"}
            if options:
                ET.SubElement(master, q("flx:Instance"), name=comp.name,
                              **{k: v if isinstance(v, str) else float_text(v) for k, v in options.items()})
        for inst, var, value in self.extra_starts:
            ET.SubElement(master, q("flx:Start"), instance=inst, variable=var, value=_json_value(value))


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip(".") or "system"


def system_to_ssd(
    system: System,
    sources: dict[str, str],
    *,
    open_loop: bool = False,
    commands: dict[str, float] | None = None,
    parameters_source: str | None = None,
    inline: bool = True,
    checked: CheckedSystem | None = None,
) -> ET.ElementTree:
    """The SSD tree of ``system`` (see `export_ssp` for the arguments).

    Parameters
    ----------
    system : System
    sources : dict of str to str
        Instance name -> ``source`` attribute of its component.
    parameters_source : str, optional
        ``source`` of the system-level parameter binding (e.g. ``"resources/robot.ssv"``); none
        written when omitted.
    checked : CheckedSystem, optional
        ``system.check()``, when the caller has it.

    Returns
    -------
    xml.etree.ElementTree.ElementTree
    """
    tree, _ = _documents(system, sources, open_loop, commands, parameters_source, inline, checked)
    return tree


def _documents(system: System, sources: dict[str, str], open_loop: bool, commands: dict[str, float] | None,
               parameters_source: str | None, inline: bool,
               checked: CheckedSystem | None) -> tuple[ET.ElementTree, ET.Element]:
    checked = checked if checked is not None else system.check()
    commands = dict(commands or {})
    unknown = sorted(set(commands) - set(system.commands))
    if unknown:
        raise SystemDefinitionError(
            f"held command value for {', '.join(map(repr, unknown))}: the system's commands are "
            f"{', '.join(system.commands) or 'none'}"
        )
    for sig, value in commands.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SystemDefinitionError(f"held command {sig} = {value!r}: give a number (volts)")
    writer = _Writer(system, checked, sources, open_loop, commands, parameters_source, inline)
    root, ssv = writer.ssd()
    return ET.ElementTree(root), ssv


def export_ssp(
    system: System,
    path: str | Path,
    *,
    open_loop: bool = False,
    commands: dict[str, float] | None = None,
    inline: bool = True,
) -> Path:
    """Write ``system`` as an ``.ssp`` archive: SystemStructure.ssd, ``resources/<system>.ssv`` and the FMUs.

    Parameters
    ----------
    system : System
        The system; it is checked first (`System.check`), built-in model names are resolved to
        their ``.fmu`` files, which are copied into ``resources/``.
    path : path
        The ``.ssp`` to write (replaced atomically).
    open_loop : bool
        Leave the controller connectors and the links to them out (tools without a controller,
        libcosim and ecos, then load the file); the controller's signal map is kept in our
        annotation only.
    commands : dict of str to float, optional
        Values to hold the controller commands at, written as start values of the commanded
        inputs (e.g. ``{"q1": 0.6, "q2": -0.3}``); with ``open_loop`` these drive the run in other tools.
    inline : bool
        Also write the start values inline in each component (what libcosim and ecos apply); the
        system-level ``.ssv`` is always written.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    FmuFileError
        An FMU of the system does not exist.
    SystemDefinitionError
        The system does not pass its checks, or a held command is not one of its commands.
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
    ssv_name = f"resources/{_safe_name(system.name)}.ssv"
    tree, ssv = _documents(system, sources, open_loop, commands, ssv_name, inline, None)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("SystemStructure.ssd", ET.tostring(tree.getroot(), encoding="utf-8", xml_declaration=True))
            zf.writestr(ssv_name, ET.tostring(ssv, encoding="utf-8", xml_declaration=True))
            for arcname, fmu in files.items():
                zf.write(fmu, arcname)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    logger.info("SSP written to %s (%s)", path, "open loop" if open_loop else "with controller connectors")
    return path


__all__ = ["export_ssp", "system_to_ssd"]
