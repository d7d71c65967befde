"""The checks a `cosim.system.System` passes before anything runs, and what they resolve.

`CheckedSystem` holds the opened FMU files and, per instance, the interface it runs with and how
(`InstanceDrive`), its start values converted to the variables' types, and the shapes of its FMI 3
arrays (after structural parameters). Signals are referred to as ``instance.variable``; an element
of an FMI 3 array as ``instance.variable[i]`` or ``instance.variable[i,j]`` (1-based, row-major,
as Modelica and FMI 2 flattened names write them). A name that exists as written (an FMI 2
variable called ``x[1]``) is always that variable.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass
from typing import Any

from cosim.errors import SystemDefinitionError
from cosim.fmi_types import SIGNAL_TYPES, TYPES
from cosim.fmu_file import CO_SIMULATION, INTERFACES, MODEL_EXCHANGE, FmuFile, VariableInfo
from cosim.me_settings import MeSolverSettings
from cosim.start_values import coerce_start
from cosim.system import PORT_NAME, MasterSettings, System, split_ref

logger = logging.getLogger(__name__)

_ELEMENT = re.compile(r"^(?P<base>.+)\[(?P<index>\s*\d+\s*(,\s*\d+\s*)*)\]$")
#: Relative tolerance of "an integer divisor of the communication step".
_DIVISOR_RTOL = 1e-9


@dataclass(frozen=True)
class Signal:
    """A resolved reference to a variable or to one element of an array variable.

    Attributes
    ----------
    ref : str
        As written (``"plant.x[2]"``).
    instance : str
    info : VariableInfo
        The variable (the whole array for an element).
    shape : tuple of int
        Shape of the whole variable (``()`` for a scalar).
    offset : int
        Row-major position of the element (0 for a whole variable).
    size : int
        Number of values the reference stands for (1 for an element).
    element : bool
        True for one element ``var[i,...]`` of an array.
    """

    ref: str
    instance: str
    info: VariableInfo
    shape: tuple[int, ...]
    offset: int
    size: int
    element: bool = False

    @property
    def value_shape(self) -> tuple[int, ...]:
        """Shape of what the reference stands for (``()`` for a scalar or one element)."""
        return () if self.element else self.shape


@dataclass(frozen=True)
class InstanceDrive:
    """How the master drives one instance (from `cosim.system.Component.options`).

    Attributes
    ----------
    interface : str
        ``"co-simulation"`` or ``"model-exchange"``.
    substeps : int
        Co-simulation: doSteps per communication step (multi-rate); Euler: steps per communication step.
    me : MeSolverSettings or None
        Model exchange: the integrator's settings (checked).
    """

    interface: str
    substeps: int = 1
    me: MeSolverSettings | None = None


def element_names(base: str, shape: tuple[int, ...]) -> list[str]:
    """Column names of every element of an array, row-major: ``x[1,1]``, ``x[1,2]`` ..."""
    names: list[str] = []
    for flat in range(math.prod(shape)):
        idx = []
        rest = flat
        for n in reversed(shape):
            idx.append(rest % n + 1)
            rest //= n
        names.append(f"{base}[{','.join(str(i) for i in reversed(idx))}]")
    return names


class CheckedSystem:
    """A `System` whose FMUs are opened and whose definition passed every check.

    Attributes
    ----------
    system : System
    files : dict of str to FmuFile
    starts : dict of str to dict of str to object
        Start values per instance, coerced to the variables' types (lists for arrays).
    drives : dict of str to InstanceDrive
    shapes : dict of str to dict of str to tuple of int
        Shapes of the array variables per instance.
    """

    def __init__(self, system: System, files: dict[str, FmuFile]) -> None:
        self.system = system
        self.files = files
        self.starts: dict[str, dict[str, Any]] = {}
        self.drives: dict[str, InstanceDrive] = {}
        self.shapes: dict[str, dict[str, tuple[int, ...]]] = {}

    @property
    def name(self) -> str:
        """System name."""
        return self.system.name

    @property
    def settings(self) -> MasterSettings:
        """The master settings."""
        return self.system.settings

    def var(self, ref: str, what: str) -> tuple[str, VariableInfo]:
        """Resolve ``"instance.variable"`` to (instance, VariableInfo) or raise a clear error."""
        inst, name = split_ref(ref, what)
        if inst not in self.files:
            known = ", ".join(self.files)
            raise SystemDefinitionError(f"{what} {ref!r}: no instance '{inst}' (instances: {known})")
        try:
            return inst, self.files[inst].variable(name, inst)
        except KeyError as exc:
            raise SystemDefinitionError(f"{what} {ref!r}: {exc.args[0]}") from None

    def shape(self, inst: str, name: str) -> tuple[int, ...]:
        """Shape of variable ``name`` of ``inst`` (``()`` for a scalar)."""
        return self.shapes.get(inst, {}).get(name, ())

    def signal(self, ref: str, what: str) -> Signal:
        """Resolve ``instance.variable`` or ``instance.variable[i,j]`` (see the module docstring)."""
        inst, name = split_ref(ref, what)
        if inst not in self.files:
            known = ", ".join(self.files)
            raise SystemDefinitionError(f"{what} {ref!r}: no instance '{inst}' (instances: {known})")
        fmu = self.files[inst]
        if name in fmu.variables:
            info = fmu.variables[name]
            shape = self.shape(inst, name)
            return Signal(ref, inst, info, shape, 0, math.prod(shape) if shape else 1)
        match = _ELEMENT.match(name)
        if match and match.group("base") in fmu.variables:
            info = fmu.variables[match.group("base")]
            shape = self.shape(inst, info.name)
            index = [int(x) for x in match.group("index").split(",")]
            if not shape:
                raise SystemDefinitionError(f"{what} {ref!r}: '{info.name}' is a scalar, it has no elements")
            if len(index) != len(shape) or any(not 1 <= i <= n for i, n in zip(index, shape)):
                raise SystemDefinitionError(
                    f"{what} {ref!r}: index [{match.group('index')}] is outside '{info.name}' of shape "
                    f"[{', '.join(map(str, shape))}] (indices are 1-based)"
                )
            offset = 0
            for i, n in zip(index, shape):
                offset = offset * n + (i - 1)
            return Signal(ref, inst, info, shape, offset, 1, element=True)
        try:
            fmu.variable(name, inst)
        except KeyError as exc:
            raise SystemDefinitionError(f"{what} {ref!r}: {exc.args[0]}") from None
        raise AssertionError("unreachable")  # pragma: no cover

    # -- checks ------------------------------------------------------------------------------
    def validate(self) -> None:
        """Run every check (called by `System.check`)."""
        sysdef = self.system
        for comp in sysdef.components.values():
            fmu = self.files[comp.name]
            self.drives[comp.name] = self._drive(comp.name, fmu, comp.options)
            if fmu.clock_variables:
                raise SystemDefinitionError(
                    f"instance '{comp.name}': the FMU declares clocks ({', '.join(fmu.clock_variables[:4])}) "
                    "and needs clocked event handling, which this master does not support; use an FMU "
                    "export without clocks"
                )
            self.starts[comp.name] = self._starts(comp.name, fmu, comp.start)
        driven: dict[str, str] = {}
        for conn in sysdef.connections:
            src = self.signal(conn.source, "connection source")
            dst = self.signal(conn.target, "connection target")
            what = f"connection {conn.source} -> {conn.target}"
            if src.info.causality != "output":
                raise SystemDefinitionError(
                    f"{what}: '{conn.source}' has causality {src.info.causality}, not output; connect from an output"
                )
            _check_target(what, conn.target, dst)
            if src.instance == dst.instance:
                logger.debug("%s connects an instance to itself", what)
            _check_signal(what, src, dst)
            if conn.target in driven:
                raise SystemDefinitionError(
                    f"input '{conn.target}' is connected twice (from {driven[conn.target]} and "
                    f"{conn.source}); an input takes exactly one source"
                )
            driven[conn.target] = conn.source
        for signal, ref in sysdef.measured.items():
            s = self.signal(ref, f"measured signal '{signal}' ->")
            if s.info.causality != "output":
                raise SystemDefinitionError(
                    f"measured signal '{signal}' -> {ref!r} has causality {s.info.causality}; map it to an output"
                )
            _check_signal_type(f"measured signal '{signal}' -> {ref!r}", s.info, "measured")
            if s.size != 1:
                raise SystemDefinitionError(
                    f"measured signal '{signal}' -> {ref!r} is an array of shape {list(s.shape)}; "
                    f"a measured signal is one value: map one element, e.g. '{ref}[1]'"
                )
        for signal, ref in sysdef.commands.items():
            what = f"command '{signal}' -> {ref!r}"
            s = self.signal(ref, f"command '{signal}' ->")
            _check_target(what, ref, s)
            if s.info.type != "Float64" or s.size != 1:
                raise SystemDefinitionError(
                    f"{what}: the input is {s.info.type}{' array' if s.shape else ''}; controller commands "
                    "are scalar Float64 (voltages)"
                )
            if ref in driven:
                raise SystemDefinitionError(
                    f"input {ref!r} is connected twice (from {driven[ref]} and controller command "
                    f"'{signal}'); an input takes exactly one source"
                )
            driven[ref] = f"controller command '{signal}'"
        for ref in sysdef.recorded:
            s = self.signal(ref, "recorded variable")
            _check_signal_type(f"recorded variable {ref!r}", s.info, "recorded")
        order = sysdef.settings.order
        if order is not None:
            if sorted(order) != sorted(self.files):
                raise SystemDefinitionError(
                    f"order {order} must list every instance exactly once: {sorted(self.files)}"
                )
        from cosim.graph import DependencyGraph  # noqa: PLC0415 (graph imports this module)

        DependencyGraph(self)  # raises AlgebraicLoopError

    def _drive(self, inst: str, fmu: FmuFile, options: dict[str, Any]) -> InstanceDrive:
        interface = options.get("interface")
        if interface is None:
            interface = CO_SIMULATION if CO_SIMULATION in fmu.interfaces else MODEL_EXCHANGE
        elif interface not in INTERFACES:
            raise SystemDefinitionError(
                f"instance '{inst}': interface = {interface!r} unknown; use one of {', '.join(INTERFACES)}"
            )
        elif interface not in fmu.interfaces:
            offered = ", ".join(fmu.interfaces)
            raise SystemDefinitionError(
                f"instance '{inst}': {fmu.path.name} has no usable {interface} interface (it offers "
                f"{offered}); remove 'interface' or set it to one of those"
            )
        h = self.settings.step_size
        step = options.get("step_size")
        substeps = 1
        if step is not None:
            if isinstance(step, bool) or not isinstance(step, (int, float)) or not (0.0 < step <= h):
                raise SystemDefinitionError(
                    f"instance '{inst}': step_size = {step!r} must be a number in (0, {h}] (the "
                    "communication step)"
                )
            ratio = h / step
            substeps = int(round(ratio))
            if abs(ratio - substeps) > _DIVISOR_RTOL * ratio:
                raise SystemDefinitionError(
                    f"instance '{inst}': step_size = {step!r} does not divide the communication step "
                    f"{h} (ratio {ratio:.6g}); use {h}/N for an integer N, e.g. {h / max(1, math.ceil(ratio)):.6g}"
                )
        if interface == CO_SIMULATION:
            extra = sorted(k for k in ("solver", "method", "rtol", "atol") if k in options)
            if extra:
                raise SystemDefinitionError(
                    f"instance '{inst}': {', '.join(extra)} appl{'ies' if len(extra) == 1 else 'y'} to "
                    "model-exchange instances only (this one runs co-simulation); remove "
                    f"{'it' if len(extra) == 1 else 'them'} or set interface = \"model-exchange\""
                )
            return InstanceDrive(CO_SIMULATION, substeps)
        solver = options.get("solver", "cvode")
        method = options.get("method")
        if solver == "euler":
            extra = sorted(k for k in ("method", "rtol", "atol") if k in options)
            if extra:
                raise SystemDefinitionError(
                    f"instance '{inst}': {', '.join(extra)} appl{'ies' if len(extra) == 1 else 'y'} to "
                    "solver = \"cvode\" only (euler has a fixed step: set step_size)"
                )
        elif step is not None:
            raise SystemDefinitionError(
                f"instance '{inst}': step_size sets the fixed step of solver = \"euler\"; CVode chooses "
                "its own steps (set rtol / atol instead)"
            )
        me = MeSolverSettings(
            solver=solver,
            method=method if method is not None else "bdf",
            rtol=options.get("rtol", 1e-6),
            atol=options.get("atol"),
            euler_step=(h / substeps) if solver == "euler" else None,
        )
        me.validate(inst, h)
        return InstanceDrive(MODEL_EXCHANGE, substeps, me)

    def _starts(self, inst: str, fmu: FmuFile, values: dict[str, Any]) -> dict[str, Any]:
        for name in values:
            self.var(f"{inst}.{name}", "start value")
        out: dict[str, Any] = {}
        # structural parameters first: they size the arrays
        structural = {n: v for n, v in values.items() if fmu.variables[n].causality == "structuralParameter"}
        for name, value in structural.items():
            out[name] = self._coerce(inst, fmu.variables[name], value, ())
        by_vr = {v.vr: v for v in fmu.variables.values()}
        shapes: dict[str, tuple[int, ...]] = {}
        for v in fmu.variables.values():
            if not v.dimensions:
                continue
            dims = []
            for size, vr in v.dimensions:
                if size is None:
                    holder = by_vr.get(vr)
                    if holder is None:
                        raise SystemDefinitionError(
                            f"instance '{inst}': array '{v.name}' is sized by value reference {vr}, which "
                            "the FMU does not declare (broken modelDescription.xml)"
                        )
                    value = out.get(holder.name, holder.start)
                    try:
                        size = int(value)
                    except (TypeError, ValueError):
                        raise SystemDefinitionError(
                            f"instance '{inst}': array '{v.name}' is sized by '{holder.name}', which has no "
                            f"integer value ({value!r}); set it in the start values"
                        ) from None
                dims.append(size)
            shapes[v.name] = tuple(dims)
        self.shapes[inst] = shapes
        for name, value in values.items():
            if name not in out:
                out[name] = self._coerce(inst, fmu.variables[name], value, shapes.get(name, ()))
        return out

    def _coerce(self, inst: str, v: VariableInfo, value: Any, shape: tuple[int, ...]) -> Any:
        ref = f"{inst}.{v.name}"
        allowed = ("parameter", "input", "structuralParameter")
        if v.causality not in allowed or v.variability == "constant":
            raise SystemDefinitionError(
                f"start value {ref!r}: the variable has causality {v.causality} and variability "
                f"{v.variability}; only parameters and inputs take start values"
            )
        return coerce_start(ref, v, value, shape)


def _check_target(what: str, ref: str, dst: Signal) -> None:
    if dst.info.causality != "input":
        raise SystemDefinitionError(
            f"{what}: '{ref}' has causality {dst.info.causality}, not input; only inputs can be driven"
        )
    if dst.element:
        raise SystemDefinitionError(
            f"{what}: '{ref}' is one element of the array input '{dst.instance}.{dst.info.name}'; "
            "an FMU sets an array input as a whole: connect an array of the same shape to it"
        )


def _check_signal_type(what: str, v: VariableInfo, role: str) -> None:
    if v.type not in SIGNAL_TYPES:
        raise SystemDefinitionError(
            f"{what} is {v.type}; only numeric, Boolean and Enumeration variables can be {role} "
            f"({', '.join(SIGNAL_TYPES)})"
        )


def _check_signal(what: str, src: Signal, dst: Signal) -> None:
    s, d = src.info, dst.info
    if s.type not in SIGNAL_TYPES or d.type not in SIGNAL_TYPES:
        raise SystemDefinitionError(
            f"{what}: {s.type} -> {d.type}; only {', '.join(SIGNAL_TYPES)} signals can be connected"
        )
    if s.type != d.type:
        raise SystemDefinitionError(
            f"{what}: type mismatch, output '{src.ref}' is {s.type} but input '{dst.ref}' is "
            f"{d.type}; insert a conversion or connect a variable of the same type"
        )
    if s.type == "Enumeration" and s.declared_type and d.declared_type and s.declared_type != d.declared_type:
        raise SystemDefinitionError(
            f"{what}: enumeration mismatch, output '{src.ref}' is {s.declared_type} but input "
            f"'{dst.ref}' is {d.declared_type}"
        )
    src_shape, dst_shape = src.value_shape, dst.value_shape
    if src_shape != dst_shape:
        raise SystemDefinitionError(
            f"{what}: shape mismatch, output '{src.ref}' has shape {list(src_shape)} but input "
            f"'{dst.ref}' has shape {list(dst_shape)}; connect arrays of the same shape"
        )
    if s.unit and d.unit and s.unit != d.unit:
        same_base = s.base_unit is not None and d.base_unit is not None and s.base_unit == d.base_unit
        if not same_base:
            base = ""
            if s.base_unit is not None and d.base_unit is not None:
                base = f" (base units {s.base_unit} vs {d.base_unit})"
            raise SystemDefinitionError(
                f"{what}: unit mismatch, output '{src.ref}' is in {s.unit} but input '{dst.ref}' "
                f"expects {d.unit}{base}; connect a variable of the same quantity"
            )
    elif s.unit and d.unit and s.base_unit and d.base_unit and s.base_unit != d.base_unit:
        raise SystemDefinitionError(
            f"{what}: both in '{s.unit}' but the FMUs declare different base units "
            f"({s.base_unit} vs {d.base_unit})"
        )


__all__ = ["CheckedSystem", "InstanceDrive", "Signal", "element_names", "PORT_NAME", "TYPES"]
