"""Export a whole system (plant + amplifiers + sensors) as one container FMU.

Uses fmpy's container tool (`fmpy.container_fmu`): the container is an FMI 2.0 (or 3.0)
co-simulation FMU whose inputs are the system's controller commands, whose outputs are the
measured signals plus any extra variables asked for, and whose parameters are the system's start
values (set in the inner FMUs when the container is instantiated). Simulink, OpenModelica or any
FMI importer can then run the robot as one block with its own controller.

Semantics of the container's doStep(t_k -> t_k + Ts) (fmpy's implementation): the connections
are copied once, in the order written (we write them in signal-flow order, so a chain
amplifier -> plant sees the command set at t_k), then every inner FMU steps from t_k: this is the
master's ``jacobi`` algorithm. fmpy's container reports its outputs as sampled when the
connections were copied, so the value a host reads at t_{k+1} is the system's value at t_k: a
uniform one-step output delay (the tests check that the container run in fmpy and in libcosimpy
equals the master's Jacobi run shifted by one step, to 1e-9).
"""

from __future__ import annotations

import copy
import logging
import tempfile
import zipfile
from pathlib import Path
from typing import Any

from cosim.errors import SystemDefinitionError
from cosim.graph import DependencyGraph
from cosim.system import PORT_NAME, System, split_ref

logger = logging.getLogger(__name__)

_FMI2_TYPES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String"}


def _start_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def export_container(
    system: System,
    path: str | Path,
    outputs: dict[str, str] | None = None,
    fmi: int = 2,
    parallel: bool = False,
) -> Path:
    """Write ``system`` as a container FMU.

    Parameters
    ----------
    system : System
        The system (its commands become inputs, measured signals outputs, start values parameters).
    path : path
        The ``.fmu`` to write.
    outputs : dict, optional
        Extra outputs ``{container name: "instance.variable"}`` (e.g. ``{"phi1": "plant.phi1"}``).
    fmi : int
        FMI version of the container (2 or 3); the inner FMUs keep their own version.
    parallel : bool
        Step the inner FMUs in parallel threads (fmpy's ``parallelDoStep``).

    Returns
    -------
    pathlib.Path
    """
    from fmpy import read_model_description
    from fmpy.container_fmu.cli import create_container_fmu
    from fmpy.container_fmu.config import Component, Configuration, Connection
    from fmpy.model_description import CoSimulation, DefaultExperiment, ModelDescription, ModelVariable

    if fmi not in (2, 3):
        raise SystemDefinitionError(f"container FMI version must be 2 or 3, got {fmi}")
    checked = system.check()
    graph = DependencyGraph(checked)
    components: dict[str, Any] = {}
    mds: dict[str, Any] = {}
    for name, fmu in checked.files.items():
        drive = checked.drives[name]
        if drive.interface != "co-simulation" or drive.substeps != 1:
            what = "runs model exchange" if drive.interface != "co-simulation" else "has its own step_size"
            raise SystemDefinitionError(
                f"instance '{name}' {what}: fmpy's container steps co-simulation FMUs at one common step; "
                "export a system of single-rate co-simulation instances"
            )
        if checked.settings.loops != "refuse" and graph.loops:
            raise SystemDefinitionError(
                "the system has algebraic loops solved by the master (loops = \"solve\"); fmpy's container "
                "cannot iterate them"
            )
        md = read_model_description(str(fmu.path))
        if md.fmiVersion != "2.0":
            raise SystemDefinitionError(
                f"instance '{name}' is FMI {md.fmiVersion}: fmpy's container runs FMI 2.0 inner FMUs; "
                "build the system with fmi = 2"
            )
        mds[name] = {v.name: v for v in md.modelVariables}
        components[name] = Component(name=name, filename=Path(fmu.path), modelDescription=md)
    if len({Path(c.filename).stem for c in components.values()}) != len(components):
        # fmpy's container extracts each inner FMU to resources/<file stem>: instances that share an
        # .fmu file share that folder, which is fine (one extraction, several instances)
        logger.debug("inner FMUs shared by several instances: %s", [c.filename for c in components.values()])

    def vtype(t: str) -> str:
        return _FMI2_TYPES.get(t, t) if fmi == 2 else t

    def var(ref: str):
        inst, name = split_ref(ref, "container variable")
        return components[inst], mds[inst][name], checked.files[inst].variables[name]

    variables = [ModelVariable(type="Real" if fmi == 2 else "Float64", variability="continuous",
                               causality="independent", name="time")]
    mappings: dict[Any, list] = {}
    for sig, ref in system.commands.items():
        comp, mv, info = var(ref)
        cv = ModelVariable(type=vtype(info.type), variability="continuous", causality="input", name=sig, start="0.0")
        variables.append(cv)
        mappings[cv] = [(comp, mv)]
    exposed = dict(system.measured)
    exposed.update(outputs or {})
    for sig, ref in exposed.items():
        comp, mv, info = var(ref)
        cv = ModelVariable(type=vtype(info.type), variability="continuous" if info.type == "Float64" else "discrete",
                           causality="output", initial="calculated", name=sig)
        variables.append(cv)
        mappings[cv] = [(comp, mv)]
    for inst, starts in checked.starts.items():
        for name, value in starts.items():
            info = checked.files[inst].variables[name]
            cv = ModelVariable(type=vtype(info.type), variability="fixed", causality="parameter",
                               initial="exact", name=f"{inst}.{name}", start=_start_text(value))
            variables.append(cv)
            mappings[cv] = [(components[inst], mds[inst][name])]
    rank = {n: i for i, n in enumerate(graph.communication_order) if n != PORT_NAME}
    conns = sorted(system.connections, key=lambda c: rank.get(split_ref(c.source, "source")[0], -1))
    connections = []
    for c in conns:
        sc, smv, sinfo = var(c.source)
        tc, tmv, _ = var(c.target)
        # fmpy writes the connection type from the inner variable; its container runtime expects
        # FMI 3 type names (Float64, Int32) even for FMI 2 inner FMUs
        smv, tmv = copy.copy(smv), copy.copy(tmv)
        smv.type = tmv.type = sinfo.type
        connections.append(Connection(sc, [smv], tc, [tmv]))
    h = system.settings.step_size
    md = ModelDescription(
        fmiVersion=f"{fmi}.0",
        modelName=system.name,
        instantiationToken="{" + "00000000-0000-4000-8000-" + f"{abs(hash(system.name)) % 10**12:012d}" + "}",
        description=f"Container FMU of system '{system.name}' exported by flexlink-cosim",
        defaultExperiment=DefaultExperiment(startTime=str(system.settings.start_time),
                                            stopTime=str(system.settings.stop_time), stepSize=repr(h)),
        coSimulation=CoSimulation(fixedInternalStepSize=h),
        modelVariables=variables,
    )
    if fmi == 2:
        md.guid = md.instantiationToken
    config = Configuration(parallelDoStep=parallel, modelDescription=md, components=list(components.values()),
                           connections=connections, variableMappings=mappings)
    path = Path(path).resolve()
    with tempfile.TemporaryDirectory(prefix="flexlink-container-") as tmp:
        unzip = Path(tmp) / "unzip"
        unzip.mkdir()
        raw = Path(tmp) / "raw.fmu"
        create_container_fmu(config, unzip, raw)
        # fmpy's packer archives its own half-written Container.zip into the FMU: leave it out
        with zipfile.ZipFile(raw) as zin, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zout:
            for info in zin.infolist():
                if info.filename != "Container.zip":
                    zout.writestr(info, zin.read(info.filename))
    logger.info("container FMU written to %s", path)
    return path
