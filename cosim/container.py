"""Export a whole system (plant + amplifiers + sensors) as one container FMU.

Uses fmpy's container tool (`fmpy.container_fmu`): the container is an FMI 2.0 (or 3.0)
co-simulation FMU whose inputs are the system's controller commands, whose outputs are the
measured signals plus any extra variables asked for, and whose parameters are the system's start
values (set in the inner FMUs when the container is instantiated). Simulink, OpenModelica or any
FMI importer can then run the robot as one block with its own controller. The inner FMUs may be
FMI 2.0 or 3.0 (fmpy's container runtime loads both), the container itself FMI 2.0 or 3.0.

Semantics of fmpy's container (measured on its runtime, checked by the tests):

* a container input is written straight into the inner FMU's input it maps to, and a container
  output is read straight from the inner FMU's output;
* the internal connections are copied (in the order written: signal-flow order) once when
  initialization ends, and in every ``doStep(t_k -> t_k + Ts)`` *after* every inner FMU has stepped
  from t_k (the inner FMUs step like the master's ``jacobi``);

so the outputs read at any communication point are consistent (the sensors see the plant's
current outputs), but the inputs a host sets before ``doStep(t_k)`` reach the plant through the
internal amplifier -> plant connection only at the end of that step: **the container applies its
commands one step late** (over its first step the plant runs on the commands' start values, 0 V).
In closed loop, a host around the container computes exactly what the master computes on the
uncontained system when the controller's commands reach the FMUs one step late
(`DelayedCommandPort`); for an open-loop run from rest (the built-in robots at t_0: static
friction holds them through one step of zero torque) that is a uniform one-step shift, the
container reading at t_{k+1} what the master's run gives at t_k.

The ``ModelStructure`` is complete: every output is listed with the container inputs it depends
on directly, composed from the inner FMUs' declared dependencies (an output depends on a
container input when both map to the same inner FMU and the FMU declares that its output depends
on that input; an undeclared dependency means every input of that FMU). The internal connections
add no direct dependency: they are copied only inside ``doStep``. The InitialUnknowns are the
outputs, each depending on the container inputs and parameters of its inner FMU and of the inner
FMUs upstream of it (the connections are copied when initialization ends). So a host (our
master among them) can close a control loop around the container.
"""

from __future__ import annotations

import copy
import logging
import tempfile
import uuid
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import SystemDefinitionError
from cosim.graph import DependencyGraph
from cosim.system import PORT_NAME, CheckedSystem, System, split_ref

logger = logging.getLogger(__name__)

#: Our type names -> FMI 2.0 variable element names (the only types an FMI 2.0 container can have).
_FMI2_TYPES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String",
               "Enumeration": "Integer"}
#: Types fmpy's container can hold as variables (start values and mappings) in an FMI 3.0 container.
_FMI3_TYPES = ("Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64",
               "Boolean", "String")


def _start_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, bytes):
        return value.hex()
    return str(value)


def _check_containable(checked: CheckedSystem, graph: DependencyGraph) -> None:
    if checked.settings.loops != "refuse" and graph.loops:
        raise SystemDefinitionError(
            "the system has algebraic loops solved by the master (loops = \"solve\"); fmpy's container "
            "cannot iterate them"
        )
    for name in checked.files:
        drive = checked.drives[name]
        if drive.interface != "co-simulation" or drive.substeps != 1:
            what = "runs model exchange" if drive.interface != "co-simulation" else "has its own step_size"
            raise SystemDefinitionError(
                f"instance '{name}' {what}: fmpy's container steps co-simulation FMUs at one common step; "
                "export a system of single-rate co-simulation instances"
            )


def output_dependencies(checked: CheckedSystem, outputs: dict[str, str],
                        inputs: dict[str, str]) -> dict[str, list[str]]:
    """The container inputs each container output depends on directly (see the module docstring).

    Parameters
    ----------
    checked : CheckedSystem
    outputs, inputs : dict of str to str
        Container variable name -> ``"instance.variable"``.

    Returns
    -------
    dict of str to list of str
        Output name -> container input names, in the order of ``inputs``.
    """
    out: dict[str, list[str]] = {}
    for name, ref in outputs.items():
        inst, var = split_ref(ref, "container output")
        info = checked.files[inst].variables[var.split("[")[0]]
        deps = []
        for iname, iref in inputs.items():
            i_inst, i_var = split_ref(iref, "container input")
            if i_inst == inst and (info.depends_on is None or i_var in info.depends_on):
                deps.append(iname)
        out[name] = deps
    return out


def initial_dependencies(checked: CheckedSystem, outputs: dict[str, str], inputs: dict[str, str],
                         parameters: dict[str, str]) -> dict[str, list[str]]:
    """Container inputs and parameters each output may depend on at initialization.

    Those of its own inner FMU and of every inner FMU upstream of it through internal connections.
    """
    upstream: dict[str, set[str]] = {inst: set() for inst in checked.files}
    for c in checked.system.connections:
        src, dst = split_ref(c.source, "connection")[0], split_ref(c.target, "connection")[0]
        upstream[dst].add(src)

    def closure(inst: str) -> set[str]:
        seen, todo = {inst}, [inst]
        while todo:
            for u in upstream[todo.pop()]:
                if u not in seen:
                    seen.add(u)
                    todo.append(u)
        return seen

    out: dict[str, list[str]] = {}
    for name, ref in outputs.items():
        feeders = closure(split_ref(ref, "container output")[0])
        out[name] = [n for table in (inputs, parameters) for n, r in table.items()
                     if split_ref(r, "container variable")[0] in feeders]
    return out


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
        FMI version of the container (2 or 3); the inner FMUs keep their own version (2 or 3).
    parallel : bool
        Step the inner FMUs in parallel threads (fmpy's ``parallelDoStep``).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    SystemDefinitionError
        The system cannot be held by fmpy's container (model exchange, multi-rate, solved loops,
        array or FMI-3-only types in an FMI 2.0 container, a name used twice).
    """
    from fmpy import read_model_description
    from fmpy.container_fmu.cli import create_container_fmu
    from fmpy.container_fmu.config import Component, Configuration, Connection
    from fmpy.model_description import CoSimulation, DefaultExperiment, ModelDescription, ModelVariable, Unknown

    if fmi not in (2, 3):
        raise SystemDefinitionError(f"container FMI version must be 2 or 3, got {fmi}")
    checked = system.check()
    graph = DependencyGraph(checked)
    _check_containable(checked, graph)
    components: dict[str, Any] = {}
    mds: dict[str, Any] = {}
    units: dict[str, Any] = {}
    for name, fmu in checked.files.items():
        md = read_model_description(str(fmu.path))
        mds[name] = {v.name: v for v in md.modelVariables}
        for u in md.unitDefinitions or []:
            units.setdefault(u.name, u)
        components[name] = Component(name=name, filename=Path(fmu.path), modelDescription=md)

    def vtype(t: str, what: str) -> str:
        if fmi == 2:
            if t not in _FMI2_TYPES:
                raise SystemDefinitionError(
                    f"{what} is {t}, which an FMI 2.0 container cannot hold; export with fmi=3"
                )
            return _FMI2_TYPES[t]
        if t not in _FMI3_TYPES:
            raise SystemDefinitionError(f"{what} is {t}, which fmpy's container cannot hold")
        return t

    def var(ref: str, what: str):
        s = checked.signal(ref, what)
        if s.shape:
            raise SystemDefinitionError(f"{what} {ref!r} is an array; fmpy's container maps scalars only")
        inst, name = split_ref(ref, what)
        return components[inst], mds[inst][name], s.info

    names: set[str] = {"time"}

    def new_variable(name: str, **kwargs: Any) -> Any:
        if name in names:
            raise SystemDefinitionError(f"container variable name '{name}' is used twice; rename one output")
        names.add(name)
        return ModelVariable(name=name, **kwargs)

    variables = [ModelVariable(type="Real" if fmi == 2 else "Float64", variability="continuous",
                               causality="independent", name="time")]
    mappings: dict[Any, list] = {}
    by_name: dict[str, Any] = {}
    inputs = dict(system.commands)
    for sig, ref in inputs.items():
        comp, mv, info = var(ref, f"command '{sig}' ->")
        inst, v = split_ref(ref, "command")
        start = checked.starts.get(inst, {}).get(v, info.start if info.start is not None else 0.0)
        cv = new_variable(sig, type=vtype(info.type, f"command '{sig}'"), variability="continuous",
                          causality="input", start=_start_text(float(start)), unit=info.unit)
        variables.append(cv)
        mappings[cv] = [(comp, mv)]
        by_name[sig] = cv
    exposed = dict(system.measured)
    exposed.update(outputs or {})
    for sig, ref in exposed.items():
        comp, mv, info = var(ref, f"output '{sig}' ->")
        if info.causality != "output":
            raise SystemDefinitionError(f"container output '{sig}' -> {ref!r} is not an output of its FMU")
        float_kind = info.type in ("Float64", "Float32")
        cv = new_variable(sig, type=vtype(info.type, f"output '{sig}'"),
                          variability="continuous" if float_kind else "discrete", causality="output",
                          initial="calculated", unit=info.unit if float_kind else None)
        variables.append(cv)
        mappings[cv] = [(comp, mv)]
        by_name[sig] = cv
    parameters: dict[str, str] = {}
    connected = {c.target for c in system.connections}
    for inst, starts in checked.starts.items():
        for name, value in starts.items():
            ref = f"{inst}.{name}"
            info = checked.files[inst].variables[name]
            if ref in inputs.values() or ref in connected or info.causality not in ("parameter", "input"):
                continue  # a commanded or connected input: its value comes from elsewhere
            what = f"start value '{ref}'"
            if isinstance(value, list):
                raise SystemDefinitionError(f"{what} is an array; fmpy's container holds scalar parameters only")
            cv = new_variable(ref, type=vtype(info.type, what), variability="fixed", causality="parameter",
                              initial="exact", start=_start_text(value),
                              unit=info.unit if info.type in ("Float64", "Float32") else None)
            variables.append(cv)
            mappings[cv] = [(components[inst], mds[inst][name])]
            by_name[cv.name] = cv
            parameters[cv.name] = ref
    rank = {n: i for i, n in enumerate(graph.communication_order) if n != PORT_NAME}
    conns = sorted(system.connections, key=lambda c: rank.get(split_ref(c.source, "source")[0], -1))
    connections = []
    for c in conns:
        sc, smv, sinfo = var(c.source, "connection source")
        tc, tmv, _ = var(c.target, "connection target")
        # fmpy writes the connection type from the inner variable; its container runtime expects
        # FMI 3 type names (Float64, Int32) even for FMI 2 inner FMUs
        smv, tmv = copy.copy(smv), copy.copy(tmv)
        smv.type = tmv.type = sinfo.type
        connections.append(Connection(sc, [smv], tc, [tmv]))
    h = system.settings.step_size
    used_units = [units[v.unit] for v in variables if v.unit in units]
    md = ModelDescription(
        fmiVersion=f"{fmi}.0",
        modelName=system.name,
        instantiationToken="{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"flexlink-cosim:container:{system.name}")) + "}",
        description=f"Container FMU of system '{system.name}' exported by flexlink-cosim",
        generationTool="flexlink-cosim (fmpy container)",
        defaultExperiment=DefaultExperiment(startTime=str(system.settings.start_time),
                                            stopTime=str(system.settings.stop_time), stepSize=repr(h)),
        coSimulation=CoSimulation(fixedInternalStepSize=h),
        modelVariables=variables,
        unitDefinitions=list({u.name: u for u in used_units}.values()),
    )
    for v in variables:
        if v.unit is not None and v.unit not in units:
            v.unit = None  # an inner FMU named a unit without defining it: leave it out
    out_refs = {n: r for n, r in exposed.items()}
    deps = output_dependencies(checked, out_refs, inputs)
    init = initial_dependencies(checked, out_refs, inputs, parameters)
    md.outputs = [Unknown(variable=by_name[n], dependencies=[by_name[d] for d in deps[n]]) for n in out_refs]
    md.initialUnknowns = [Unknown(variable=by_name[n], dependencies=[by_name[d] for d in init[n]])
                          for n in out_refs]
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
        tmp_out = path.with_name(f".{path.name}.tmp")
        with zipfile.ZipFile(raw) as zin, zipfile.ZipFile(tmp_out, "w", zipfile.ZIP_DEFLATED) as zout:
            for info in zin.infolist():
                if info.filename != "Container.zip":
                    zout.writestr(info, zin.read(info.filename))
        tmp_out.replace(path)
    logger.info("container FMU written to %s", path)
    return path


class DelayedCommandPort:
    """The uncontained equivalent of a controller around a container FMU (see the module docstring).

    Wraps a controller port so that its commands reach the FMUs one step late: at t_k the FMUs get
    the command the controller computed at t_(k-1), over the first step ``initial``.

    Parameters
    ----------
    port : ControllerPort
        The controller.
    initial : sequence of float, optional
        Commands held over the first step (default: zeros, the container inputs' start values).
    """

    def __init__(self, port: Any, initial: Sequence[float] | None = None) -> None:
        self.port = port
        self.measured = tuple(port.measured)
        self.commands = tuple(port.commands)
        self.sample_time = port.sample_time
        self._initial = np.zeros(len(self.commands)) if initial is None else np.asarray(initial, dtype=float)
        self._held = self._initial.copy()
        self._fresh = np.zeros(len(self.commands))

    def reset(self) -> None:
        """Reset the wrapped port and the held command."""
        self.port.reset()
        self._held = self._initial.copy()

    def exchange(self, t: float, measured: np.ndarray, out: np.ndarray) -> None:
        """Apply the previous command, compute the next one."""
        self.port.exchange(t, measured, self._fresh)
        out[:] = self._held
        self._held = self._fresh.copy()

    def close(self) -> None:
        """Close the wrapped port."""
        self.port.close()


__all__ = ["export_container", "output_dependencies", "initial_dependencies", "DelayedCommandPort"]
