"""A co-simulation system: FMU instances, start values, connections, controller port, recording.

Build one in Python::

    sys = (System("demo", step_size=0.002, stop_time=1.0)
           .add_fmu("amp", "MotorAmplifier", start={"n": 50.0})
           .add_fmu("plant", "FlexLink1DOF")
           .connect("amp.tau", "plant.tau")
           .measure("theta_m", "plant.theta_m")
           .command("q", "amp.u")
           .record("plant.theta_l"))
    checked = sys.check()          # every definition error is raised here, before anything runs

or load the same from TOML with `cosim.system_toml.load_system` (format: ``docs/systems.md``).
An ``fmu`` is either a path to a ``.fmu`` file (relative paths are relative to ``base_dir``) or the
name of one of our built-in models, resolved with ``fmus.path(name, fmi=...)``.
"""

from __future__ import annotations

import copy
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.errors import FmuFileError, SystemDefinitionError
from cosim.fmu_file import FmuFile

logger = logging.getLogger(__name__)

ALGORITHMS = ("gauss-seidel", "jacobi")
#: Instance name reserved for the controller port in recorded column names (``port.q1``).
PORT_NAME = "port"


#: Keys of `Component.options`: how an instance is driven (see docs/systems.md).
COMPONENT_OPTIONS = ("interface", "solver", "method", "rtol", "atol", "step_size")
LOOP_POLICIES = ("refuse", "solve")
NAN_POLICIES = ("error", "warn")


@dataclass
class Component:
    """One FMU instance of a system.

    Attributes
    ----------
    name, fmu, fmi, start
        Instance name, FMU path or built-in model name, FMI version of a built-in model, start values.
    options : dict
        How the instance is driven (every key optional): ``interface`` (``"co-simulation"`` or
        ``"model-exchange"``; default co-simulation when the FMU has both), ``solver`` (model
        exchange: ``"cvode"`` or ``"euler"``), ``method`` (CVode: ``"bdf"`` or ``"adams"``),
        ``rtol``, ``atol`` (CVode tolerances), ``step_size`` (co-simulation: the instance's own
        step, an integer divisor of the communication step; Euler: its fixed step).
    """

    name: str
    fmu: str
    fmi: int | None = None
    start: dict[str, Any] = field(default_factory=dict)
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Connection:
    """An output ``source`` (``"instance.variable"``) feeding an input ``target``."""

    source: str
    target: str


@dataclass
class MasterSettings:
    """Settings of the fixed-step master.

    Attributes
    ----------
    step_size : float
        Communication step Ts [s]; the controller port is exchanged once per step.
    stop_time : float
        End of the run [s].
    start_time : float
        Start of the run [s].
    algorithm : str
        ``"gauss-seidel"`` (sequential, newest values, order from the dependency graph unless
        ``order`` is given) or ``"jacobi"`` (all FMUs step in parallel from the same inputs).
    order : list of str or None
        Explicit Gauss-Seidel stepping order (instance names), overriding the derived one.
    record_every : int
        Record every k-th communication point.
    loops : str
        ``"refuse"`` (default): an algebraic loop is a definition error; ``"solve"``: its inputs
        are iterated at each communication point (`cosim.loops`).
    loop_tolerance : float
        Convergence test of ``"solve"``: every iterated input changes by less than
        ``loop_tolerance * max(|u|, 1)``.
    nan : str
        ``"error"`` (default): a NaN or infinite FMU output stops the run naming the FMU and the
        variable; ``"warn"``: the run goes on and each such column is reported once.
    """

    step_size: float
    stop_time: float
    start_time: float = 0.0
    algorithm: str = "gauss-seidel"
    order: list[str] | None = None
    record_every: int = 1
    loops: str = "refuse"
    loop_tolerance: float = 1e-10
    nan: str = "error"


def split_ref(ref: str, what: str) -> tuple[str, str]:
    """Split ``"instance.variable"`` (the variable may itself contain dots)."""
    if not isinstance(ref, str) or "." not in ref:
        raise SystemDefinitionError(
            f"{what} {ref!r} must be written 'instance.variable' (e.g. 'plant.theta1')"
        )
    inst, var = ref.split(".", 1)
    return inst, var


class System:
    """Declarative description of a co-simulation system (see the module docstring).

    Parameters
    ----------
    name : str
        Name of the system (used for run folders and metadata).
    step_size, stop_time, start_time, algorithm, order, record_every, loops, loop_tolerance, nan
        See `MasterSettings`.
    base_dir : path, optional
        Folder relative FMU paths are resolved against (the TOML file's folder).
    """

    def __init__(
        self,
        name: str,
        step_size: float,
        stop_time: float,
        start_time: float = 0.0,
        algorithm: str = "gauss-seidel",
        order: list[str] | None = None,
        record_every: int = 1,
        base_dir: str | Path | None = None,
        loops: str = "refuse",
        loop_tolerance: float = 1e-10,
        nan: str = "error",
    ) -> None:
        self.name = name
        self.settings = MasterSettings(step_size, stop_time, start_time, algorithm, order, record_every,
                                       loops, loop_tolerance, nan)
        self.base_dir = Path(base_dir) if base_dir is not None else Path.cwd()
        self.components: dict[str, Component] = {}
        self.connections: list[Connection] = []
        self.measured: dict[str, str] = {}
        self.commands: dict[str, str] = {}
        self.recorded: list[str] = []
        self.description = ""
        #: Control law of ``flexlink run`` when none is named (``[controller] law``; a
        #: ``controller.registry`` name), and its keyword settings (``[controller] params``).
        self.default_law: str | None = None
        self.law_params: dict[str, Any] = {}

    # -- builder API -----------------------------------------------------------------------
    def add_fmu(
        self,
        name: str,
        fmu: str | Path,
        start: dict[str, Any] | None = None,
        fmi: int | None = None,
        **options: Any,
    ) -> "System":
        """Add an FMU instance ``name`` from a ``.fmu`` path or a built-in model name.

        ``options`` are the keys of `Component.options` (``interface``, ``solver``, ``method``,
        ``rtol``, ``atol``, ``step_size``); they are checked against the FMU by `check`.
        """
        if not name or "." in name or name == PORT_NAME:
            raise SystemDefinitionError(
                f"instance name {name!r} is invalid: use a non-empty name without dots, not "
                f"'{PORT_NAME}'"
            )
        if name in self.components:
            raise SystemDefinitionError(f"instance '{name}' is declared twice; rename one of them")
        if fmi not in (None, 2, 3):
            raise SystemDefinitionError(f"instance '{name}': fmi = {fmi!r}; use 2 or 3")
        self.components[name] = Component(name, str(fmu), fmi, dict(start or {}), _options(name, options))
        return self

    def set_start(self, ref: str, value: Any) -> "System":
        """Set the start value of ``"instance.variable"`` (a parameter or an input)."""
        inst, var = split_ref(ref, "start value")
        if inst not in self.components:
            raise SystemDefinitionError(f"start value {ref!r}: no instance '{inst}' in the system")
        self.components[inst].start[var] = value
        return self

    def connect(self, source: str, target: str) -> "System":
        """Connect output ``source`` to input ``target`` (both ``"instance.variable"``)."""
        self.connections.append(Connection(source, target))
        return self

    def measure(self, signal: str, ref: str) -> "System":
        """Expose output ``ref`` to the controller as measured signal ``signal``."""
        if signal in self.measured:
            raise SystemDefinitionError(f"measured signal '{signal}' is mapped twice")
        self.measured[signal] = ref
        return self

    def command(self, signal: str, ref: str) -> "System":
        """Apply the controller command ``signal`` to input ``ref`` (zero-order hold)."""
        if signal in self.commands:
            raise SystemDefinitionError(f"command '{signal}' is mapped twice")
        self.commands[signal] = ref
        return self

    def record(self, *refs: str) -> "System":
        """Record these ``"instance.variable"`` values (controller commands are always recorded)."""
        for ref in refs:
            if ref not in self.recorded:
                self.recorded.append(ref)
        return self

    def replace_fmu(
        self,
        name: str,
        fmu: str | Path,
        variables: dict[str, str | None],
        start: dict[str, Any] | None = None,
        fmi: int | None = None,
        **options: Any,
    ) -> "System":
        """Swap the FMU of instance ``name`` for another one (e.g. a third-party sensor).

        Every connection, controller signal and recorded variable that refers to the instance is
        renamed with ``variables`` (old variable name -> new name; None drops the connections and
        recordings of a variable the new FMU does not have). Start values are replaced by ``start``.

        Raises
        ------
        SystemDefinitionError
            A variable of the old FMU is in use and not in ``variables``, or a dropped variable is
            a controller signal.
        """
        if name not in self.components:
            raise SystemDefinitionError(f"replace_fmu: no instance '{name}' in system '{self.name}'")

        def rename(ref: str, what: str) -> str | None:
            inst, var = split_ref(ref, what)
            if inst != name:
                return ref
            if var not in variables:
                raise SystemDefinitionError(
                    f"replace_fmu('{name}'): {what} {ref!r} uses variable '{var}'; map it in "
                    f"'variables' (to a variable of the new FMU, or to None to drop it)"
                )
            new = variables[var]
            return None if new is None else f"{name}.{new}"

        conns: list[Connection] = []
        for c in self.connections:
            src, dst = rename(c.source, "connection"), rename(c.target, "connection")
            if src is not None and dst is not None:
                conns.append(Connection(src, dst))
        for table, what in ((self.measured, "measured signal"), (self.commands, "command")):
            for sig, ref in list(table.items()):
                new = rename(ref, what)
                if new is None:
                    raise SystemDefinitionError(
                        f"replace_fmu('{name}'): {what} '{sig}' reads {ref!r}; it cannot be dropped"
                    )
                table[sig] = new
        self.recorded = [r for r in (rename(ref, "recorded variable") for ref in self.recorded) if r is not None]
        self.connections = conns
        self.components[name] = Component(name, str(fmu), fmi, dict(start or {}), _options(name, options))
        return self

    def copy(self) -> "System":
        """A deep copy (to vary start values without touching the original)."""
        return copy.deepcopy(self)

    # -- checking ---------------------------------------------------------------------------
    def resolve_fmu(self, comp: Component) -> Path:
        """Path of the ``.fmu`` of a component (built-in names are built on demand by ``fmus``)."""
        text = comp.fmu
        if text.endswith(".fmu") or "/" in text or "\\" in text:
            path = Path(text).expanduser()
            return path if path.is_absolute() else (self.base_dir / path)
        try:
            import fmus  # noqa: PLC0415  (optional until the FMU layer is installed)

            resolve = fmus.path
        except (ImportError, AttributeError) as exc:
            raise FmuFileError(
                f"instance '{comp.name}': '{text}' is not a file path and the built-in FMU "
                f"package is not available ({exc}); give a path to a .fmu file"
            ) from exc
        try:
            return Path(resolve(text, fmi=comp.fmi or 2))
        except Exception as exc:
            raise FmuFileError(
                f"instance '{comp.name}': cannot provide built-in FMU '{text}' (FMI "
                f"{comp.fmi or 2}): {exc}"
            ) from exc

    def check(self) -> "CheckedSystem":
        """Open every FMU and check every start value, connection, port signal and recording.

        Returns
        -------
        CheckedSystem

        Raises
        ------
        FmuFileError
            An FMU cannot be opened (see `cosim.fmu_file.FmuFile.open`).
        SystemDefinitionError
            Any inconsistency, with a message naming the instances and variables.
        """
        s = self.settings
        if s.nan not in NAN_POLICIES:
            raise SystemDefinitionError(
                f"system '{self.name}': nan = {s.nan!r} unknown; use one of {NAN_POLICIES}"
            )
        if s.loops not in LOOP_POLICIES:
            raise SystemDefinitionError(
                f"system '{self.name}': loops = {s.loops!r} unknown; use one of {LOOP_POLICIES}"
            )
        if not (isinstance(s.loop_tolerance, (int, float)) and not isinstance(s.loop_tolerance, bool)
                and 0.0 < s.loop_tolerance < 1.0):
            raise SystemDefinitionError(
                f"system '{self.name}': loop_tolerance = {s.loop_tolerance!r} must be a number in (0, 1)"
            )
        if s.algorithm not in ALGORITHMS:
            raise SystemDefinitionError(
                f"system '{self.name}': algorithm {s.algorithm!r} unknown; use one of {ALGORITHMS}"
            )
        for key in ("step_size", "stop_time", "start_time"):
            value = getattr(s, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise SystemDefinitionError(
                    f"system '{self.name}': {key} = {value!r} must be a finite number of seconds"
                )
        if not (s.step_size > 0.0):
            raise SystemDefinitionError(f"system '{self.name}': step_size must be > 0, got {s.step_size}")
        if not (s.stop_time > s.start_time):
            raise SystemDefinitionError(
                f"system '{self.name}': stop_time ({s.stop_time}) must be after start_time ({s.start_time})"
            )
        if int(s.record_every) != s.record_every or s.record_every < 1:
            raise SystemDefinitionError(f"record_every must be an integer >= 1, got {s.record_every}")
        if not self.components:
            raise SystemDefinitionError(f"system '{self.name}' has no FMU instances")
        files: dict[str, FmuFile] = {}
        for comp in self.components.values():
            path = self.resolve_fmu(comp)
            try:
                fmu = FmuFile.open(path)
            except FmuFileError as exc:
                raise FmuFileError(f"instance '{comp.name}': {exc}") from exc
            if comp.fmi is not None and comp.fmi != fmu.fmi_version:
                raise SystemDefinitionError(
                    f"instance '{comp.name}': fmi = {comp.fmi} declared but {path.name} is FMI "
                    f"{fmu.fmi_version}.0"
                )
            files[comp.name] = fmu
        checked = CheckedSystem(self, files)
        checked.validate()
        return checked


def _options(name: str, options: dict[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(options) - set(COMPONENT_OPTIONS))
    if unknown:
        raise SystemDefinitionError(
            f"instance '{name}': unknown option{'s' if len(unknown) > 1 else ''} "
            f"{', '.join(map(repr, unknown))}; allowed: {', '.join(COMPONENT_OPTIONS)}"
        )
    return {k: v for k, v in options.items() if v is not None}


from cosim.checked_system import CheckedSystem  # noqa: E402  (re-exported; it imports this module)


