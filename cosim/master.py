"""The fixed-step co-simulation master.

Per communication step k (t_k = t0 + k Ts):

1. **communication point** -- for every node of `DependencyGraph.communication_order` (FMUs whose
   outputs depend directly on a driven input, and the controller port) in signal-flow order: set
   its inputs from the signal bus and read its outputs; the controller port gets the measured
   signals at t_k and returns the commands held over [t_k, t_k + Ts) (zero-order hold);
2. record (every ``record_every``-th point);
3. **step** -- Jacobi: set the inputs of all remaining FMUs, then doStep every FMU from the same
   t_k values and read its outputs; Gauss-Seidel: for each FMU in `gauss_seidel_order`: set its
   inputs from the newest bus values (outputs at t_{k+1} of the FMUs already stepped), doStep, read.

The signal bus is one ctypes ``c_double`` array (numpy view `Master.bus`) with a slot per used
output and per controller command; FMU Float64 outputs are read into it in place.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
import time as _time
import zipfile
from collections import defaultdict
from collections.abc import Callable
from ctypes import c_double
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import CosimError, PortError, StepError
from cosim.fmu_file import FmuFile
from cosim.graph import DependencyGraph
from cosim.instance import CallFailed, FmuInstance
from cosim.port import ControllerPort
from cosim.recording import RunResult
from cosim.system import PORT_NAME, CheckedSystem, System, split_ref

logger = logging.getLogger(__name__)


def _package_version() -> str:
    try:
        from flexlink import __version__

        return __version__
    except ImportError:  # pragma: no cover
        return "unknown"


class Master:
    """Instantiate a system's FMUs once and run it (any number of times, with `reset` between).

    Parameters
    ----------
    system : System or CheckedSystem
        The system; a `System` is checked first (all definition errors raise here).
    algorithm : str, optional
        Override the system's ``"gauss-seidel"`` / ``"jacobi"``.
    step_size : float, optional
        Override the communication step.
    fmu_logging : bool
        Instantiate the FMUs with ``loggingOn`` (default). Needed by FMUs that report their errors
        only with logging on (pythonfmu); False speeds up FMUs that log on every step (e.g.
        OpenModelica's) at the price of losing their messages.

    Examples
    --------
    >>> with Master(system) as m:                    # doctest: +SKIP
    ...     result = m.run(port, out_dir="runs/x")
    """

    def __init__(
        self,
        system: System | CheckedSystem,
        algorithm: str | None = None,
        step_size: float | None = None,
        fmu_logging: bool = True,
    ) -> None:
        self.fmu_logging = fmu_logging
        if isinstance(system, System):
            if algorithm is not None or step_size is not None:
                system = system.copy()
                if algorithm is not None:
                    system.settings.algorithm = algorithm
                if step_size is not None:
                    system.settings.step_size = step_size
            system = system.check()
        elif algorithm is not None or step_size is not None:
            sysdef = system.system.copy()
            if algorithm is not None:
                sysdef.settings.algorithm = algorithm
            if step_size is not None:
                sysdef.settings.step_size = step_size
            system = CheckedSystem(sysdef, system.files)
            system.validate()
        self.checked = system
        self.settings = system.settings
        self.graph = DependencyGraph(system)
        self._tmp = Path(tempfile.mkdtemp(prefix="flexlink-cosim-"))
        self.instances: dict[str, FmuInstance] = {}
        self._runs = 0
        try:
            self._load()
            self._build()
        except BaseException:
            self.close()
            raise

    # -- setup ---------------------------------------------------------------------------------
    def _load(self) -> None:
        extracted: dict[str, Path] = {}
        for name, fmu in self.checked.files.items():
            folder = extracted.get(fmu.sha256)
            if folder is None:
                folder = self._tmp / f"{len(extracted)}-{fmu.path.stem}"
                with zipfile.ZipFile(fmu.path) as archive:  # members checked by FmuFile.open
                    archive.extractall(folder)
                extracted[fmu.sha256] = folder
            self.instances[name] = FmuInstance(name, fmu, folder, logging_on=self.fmu_logging)

    def _build(self) -> None:
        sysdef = self.checked.system
        files = self.checked.files
        # variables each instance must read: sources of connections, measured, recorded
        reads: dict[str, list[str]] = defaultdict(list)
        for ref in [c.source for c in sysdef.connections] + list(sysdef.measured.values()) + list(sysdef.recorded):
            inst, var = split_ref(ref, "variable")
            if var not in reads[inst]:
                reads[inst].append(var)
        slot: dict[str, int] = {}
        n = 0
        self._reads: dict[str, dict[str, list[tuple[str, int]]]] = {}
        for inst in files:
            by_type: dict[str, list[tuple[str, int]]] = defaultdict(list)
            for var in sorted(reads.get(inst, []), key=lambda v: (files[inst].variables[v].type, files[inst].variables[v].vr)):
                by_type[files[inst].variables[var].type].append((var, n))
                slot[f"{inst}.{var}"] = n
                n += 1
            self._reads[inst] = dict(by_type)
        self.command_names = list(sysdef.commands)
        self._cmd0 = n
        for sig in self.command_names:
            slot[f"{PORT_NAME}.{sig}"] = n
            n += 1
        self.slot = slot
        self._bus_c = (c_double * max(n, 1))()
        self.bus = np.frombuffer(self._bus_c, dtype=np.float64)
        # inputs each instance must set: connection targets and command targets
        sources: dict[str, str] = {c.target: c.source for c in sysdef.connections}
        for sig, ref in sysdef.commands.items():
            sources[ref] = f"{PORT_NAME}.{sig}"
        writes: dict[str, dict[str, list[tuple[str, int]]]] = defaultdict(lambda: defaultdict(list))
        self._sources: dict[str, set[str]] = defaultdict(set)
        for target, source in sources.items():
            inst, var = split_ref(target, "target")
            self._sources[inst].add(split_ref(source, "source")[0])
            writes[inst][files[inst].variables[var].type].append((var, slot[source]))
        self.setters: dict[str, list[Callable[[float], None]]] = {}
        self.getters: dict[str, list[Callable[[float], None]]] = {}
        self.steppers: dict[str, Callable[[float], None]] = {}
        for name, inst in self.instances.items():
            self.setters[name] = [inst.make_setter(t, p, self._bus_c) for t, p in writes.get(name, {}).items()]
            self.getters[name] = [inst.make_getter(t, p, self._bus_c) for t, p in self._reads.get(name, {}).items()]
            self.steppers[name] = inst.make_stepper(self.settings.step_size)
        self.record_columns = list(sysdef.recorded) + [f"{PORT_NAME}.{s}" for s in self.command_names]
        self._record_slots = np.array([slot[c] for c in self.record_columns], dtype=np.intp)

    # -- running ------------------------------------------------------------------------------
    def _initialize(self) -> None:
        s = self.settings
        fatal = [i.name for i in self.instances.values() if i.failed_status >= 4]
        if fatal:
            raise StepError(fatal[0], "rerun after fatal error", 4, s.start_time, 0,
                            ["a fatal FMU cannot be reset; create a new Master"])
        if self._runs:
            for inst in self.instances.values():
                inst.reset()
                inst.failed_status = 0
        self.bus[:] = 0.0
        for name, inst in self.instances.items():
            inst.initialize(self.checked.starts.get(name, {}), s.start_time, s.stop_time)
        for name in self.instances:
            for g in self.getters[name]:
                g(s.start_time)
        # every parameter's value after initialisation, for the run metadata
        self._parameters = {
            name: inst.read([v.name for v in inst.file.variables.values() if v.causality == "parameter"])
            for name, inst in self.instances.items()
        }
        self._runs += 1

    def _schedule(self, skip_redundant: bool) -> tuple[list, list, list, list, list, list]:
        """The call lists of one step.

        Returns ``(first_before, first_after, before, after, pre, steps)``: the communication-point
        calls before and after the controller exchange for the first point (everything) and for
        the following ones, the Jacobi input setters run before stepping, and the stepping list
        (Jacobi: ``(do_step, getters)``; Gauss-Seidel: ``(do_step, setters, getters)``).

        Gauss-Seidel leaves out, from the second communication point on, what cannot have changed
        since the FMU's own step: an FMU whose driven inputs all come from FMUs stepped before it
        (e.g. the sensors after the plant) already holds consistent outputs at t_k, so it is not
        re-evaluated at the communication point; an FMU fed only by the controller or by such FMUs
        (the amplifiers) does not get the same inputs set again before its step.
        """
        order = self.graph.communication_order
        comm = set(order)
        gs = self.graph.gauss_seidel_order
        pos = {n: i for i, n in enumerate(gs)}
        jacobi = self.settings.algorithm == "jacobi"

        def calls(nodes: list[str]) -> tuple[list, list]:
            before: list = []
            after: list = []
            seen_port = False
            for node in nodes:
                if node == PORT_NAME:
                    seen_port = True
                    continue
                (after if seen_port else before).extend(self.setters[node] + self.getters[node])
            return before, after

        first_before, first_after = calls(order)
        needed = list(order)
        if skip_redundant and not jacobi:
            keep: set[str] = set()
            for node in order:
                srcs = self._sources.get(node, set())
                if node == PORT_NAME or any(
                    src == PORT_NAME or src in keep or src == node or pos.get(src, -1) > pos[node]
                    for src in srcs
                ):
                    keep.add(node)
            needed = [n for n in order if n in keep]
        before, after = calls(needed)
        in_a = set(needed)
        if jacobi:
            pre = [f for n in self.instances if n not in comm for f in self.setters[n]]
            steps = [(self.steppers[n], [] if n in comm else self.getters[n]) for n in self.instances]
        else:
            pre = []
            steps = []
            for n in gs:
                srcs = self._sources.get(n, set())
                must_set = (not skip_redundant or n not in in_a
                            or any(pos.get(src, len(gs)) < pos[n] for src in srcs if src != PORT_NAME))
                steps.append((self.steppers[n], self.setters[n] if must_set else [], self.getters[n]))
        logger.debug("communication point: first %s, then %s", order, needed)
        return first_before, first_after, before, after, pre, steps

    def _bind_port(self, port: ControllerPort | None) -> tuple[np.ndarray, np.ndarray, Any]:
        sysdef = self.checked.system
        if port is None:
            if sysdef.commands:
                raise PortError(
                    f"system '{sysdef.name}' has controller commands {list(sysdef.commands)}: "
                    "pass a controller port (e.g. cosim.port.OpenLoopPort)"
                )
            return np.empty(0), np.empty(0), None
        if set(port.commands) != set(sysdef.commands):
            raise PortError(
                f"controller commands {list(port.commands)} do not match the system's "
                f"{list(sysdef.commands)}"
            )
        if not set(port.measured) <= set(sysdef.measured):
            missing = sorted(set(port.measured) - set(sysdef.measured))
            raise PortError(
                f"the controller needs measured signals {missing} that system '{sysdef.name}' does "
                f"not expose (it exposes {list(sysdef.measured)})"
            )
        ts = getattr(port, "sample_time", None)
        if ts is not None and abs(ts - self.settings.step_size) > 1e-12 * max(1.0, ts):
            raise PortError(
                f"the controller was designed for Ts = {ts} s but the system steps with "
                f"{self.settings.step_size} s; use the same sampling period"
            )
        meas_slots = np.array([self.slot[sysdef.measured[m]] for m in port.measured], dtype=np.intp)
        cmd_slots = np.array([self._cmd0 + self.command_names.index(c) for c in port.commands], dtype=np.intp)
        return meas_slots, cmd_slots, port

    def run(
        self,
        port: ControllerPort | None = None,
        duration: float | None = None,
        out_dir: str | Path | None = None,
        progress: Callable[[int, int], None] | None = None,
        metadata: dict[str, Any] | None = None,
        skip_redundant: bool = True,
    ) -> RunResult:
        """Run from ``start_time`` for ``duration`` (default: to ``stop_time``).

        Parameters
        ----------
        port : ControllerPort, optional
            The controller; required when the system maps commands.
        duration : float, optional
            Run length [s] (rounded to a whole number of steps).
        out_dir : path, optional
            Save results + metadata here (also after a failure).
        progress : callable, optional
            ``progress(k, n_steps)`` called about 200 times per run.
        metadata : dict, optional
            Extra entries for ``run.json`` (scenario, controller name, seeds ...).
        skip_redundant : bool
            Skip FMI calls whose inputs cannot have changed (see `Master._schedule`); False makes
            every call (the results are the same, a test checks it).

        Returns
        -------
        RunResult

        Raises
        ------
        StepError
            An FMU failed; ``.result`` holds (and ``out_dir`` receives) the data up to the failure.
        """
        s = self.settings
        h = s.step_size
        span = (s.stop_time - s.start_time) if duration is None else float(duration)
        if span > s.stop_time - s.start_time + 1e-9 * h:
            raise CosimError(
                f"duration {span} s exceeds the system's stop_time - start_time = "
                f"{s.stop_time - s.start_time} s (the FMUs are set up with that stop time); raise "
                "stop_time in the system"
            )
        n_steps = int(round(span / h))
        every = int(s.record_every)
        n_rows = n_steps // every + 1
        meas_slots, cmd_slots, port = self._bind_port(port)
        rec = np.zeros((n_rows, len(self._record_slots)))
        times = s.start_time + np.arange(n_rows) * (every * h)
        bus = self.bus
        measured = np.zeros(len(meas_slots))
        commands = np.zeros(len(cmd_slots))
        cmd_contig = len(cmd_slots) > 0 and bool(np.all(np.diff(cmd_slots) == 1))
        c0 = int(cmd_slots[0]) if len(cmd_slots) else 0
        c1 = c0 + len(cmd_slots)
        full_before, full_after, before, after, pre, steps = self._schedule(skip_redundant)
        if port is not None:
            port.reset()
        exchange = port.exchange if port is not None else None
        rec_slots = self._record_slots
        t0 = s.start_time
        k = 0
        t = t0
        row = 0
        report = max(1, n_steps // 200)
        failure: StepError | None = None
        other: BaseException | None = None
        # one flat list of calls per step (set inputs, doStep, read outputs, in order)
        jacobi = s.algorithm == "jacobi"
        if jacobi:
            step_ops = list(pre) + [f for stepper, gets in steps for f in [stepper, *gets]]
        else:
            step_ops = [f for stepper, sets, gets in steps for f in [*sets, stepper, *gets]]
        wall0 = _time.perf_counter()
        try:
            self._initialize()
            wall0 = _time.perf_counter()
            while True:
                t = t0 + k * h
                if k == 1:  # the first communication point evaluates everything
                    full_before, full_after = before, after
                for f in full_before:
                    f(t)
                if exchange is not None:
                    if len(meas_slots):
                        np.take(bus, meas_slots, out=measured)
                    exchange(t, measured, commands)
                    if cmd_contig:
                        bus[c0:c1] = commands
                    else:
                        bus[cmd_slots] = commands
                    for f in full_after:
                        f(t)
                if k % every == 0:
                    np.take(bus, rec_slots, out=rec[row])
                    row += 1
                if k >= n_steps:
                    break
                for f in step_ops:
                    f(t)
                k += 1
                if progress is not None and k % report == 0:
                    progress(k, n_steps)
        except CallFailed as exc:
            inst = self.instances[exc.instance]
            inst.failed_status = max(inst.failed_status, exc.status)
            failure = StepError(exc.instance, exc.function, exc.status, t, k, list(inst.log))
            logger.error("%s", failure)
        except BaseException as exc:  # controller error, Ctrl-C ...: keep what was recorded
            other = exc
        wall = _time.perf_counter() - wall0
        if progress is not None and failure is None and other is None:
            progress(n_steps, n_steps)
        result = RunResult(
            time=times[:row].copy(),
            columns=list(self.record_columns),
            data=rec[:row].copy(),
            metadata=self._metadata(port, n_steps, k, wall, failure, metadata),
            complete=failure is None and other is None,
        )
        if other is not None:
            result.metadata["interrupted"] = f"{type(other).__name__}: {other} at t = {t:.6g} s (step {k})"
        if out_dir is not None:
            result.save(out_dir)
        if other is not None:
            raise other
        if failure is not None:
            failure.result = result
            failure.saved_to = str(out_dir) if out_dir is not None else None
            raise failure
        return result

    def _metadata(
        self,
        port: ControllerPort | None,
        n_steps: int,
        k: int,
        wall: float,
        failure: StepError | None,
        extra: dict[str, Any] | None,
    ) -> dict[str, Any]:
        """The ``run.json`` contents (see `cosim.recording`)."""
        s = self.settings
        sysdef = self.checked.system
        fmus = {}
        for name, fmu in self.checked.files.items():
            fmus[name] = {
                "fmu": sysdef.components[name].fmu,
                "file": str(fmu.path),
                "model_name": fmu.model_name,
                "fmi_version": fmu.model_description.fmiVersion,
                "sha256": fmu.sha256,
                "start_values": self.checked.starts.get(name, {}),
                "parameters": getattr(self, "_parameters", {}).get(name, {}),
            }
        seeds = {f"{n}.{v}": val for n, st in self.checked.starts.items() for v, val in st.items()
                 if v == "seed" or v.endswith(".seed")}
        meta: dict[str, Any] = {
            "system": sysdef.name,
            "package_version": _package_version(),
            "master": {
                "algorithm": s.algorithm,
                "step_size": s.step_size,
                "start_time": s.start_time,
                "stop_time": s.start_time + n_steps * s.step_size,
                "record_every": s.record_every,
                "communication_order": self.graph.communication_order,
                "gauss_seidel_order": self.graph.gauss_seidel_order,
            },
            "fmus": fmus,
            "connections": [[c.source, c.target] for c in sysdef.connections],
            "controller": {
                "type": type(port).__name__ if port is not None else None,
                "measured": sysdef.measured,
                "commands": sysdef.commands,
            },
            "seeds": seeds,
            "steps_done": k,
            "wall_time_s": wall,
            "us_per_step": 1e6 * wall / max(k, 1),
            "real_time_factor": (k * s.step_size) / wall if wall > 0 else None,
        }
        if failure is not None:
            meta["failure"] = {
                "instance": failure.instance, "function": failure.function, "status": failure.status,
                "time": failure.time, "step": failure.step, "fmu_log": failure.fmu_log,
            }
        if extra:
            meta.update(extra)
        return meta

    # -- teardown -------------------------------------------------------------------------------
    def use_start_values(self, system: System) -> None:
        """Take the start values of ``system`` for the next `run` (applied after its reset).

        ``system`` must be the loaded system with other start values only (same FMU files,
        connections and port mapping), e.g. one point of a campaign sweep; its values are
        checked against the loaded FMUs exactly as at construction.
        """
        checked = CheckedSystem(system, self.checked.files)
        checked.validate()
        self.checked.starts = checked.starts

    def close(self) -> None:
        """Terminate and free every instance and delete the extracted FMUs."""
        for inst in self.instances.values():
            inst.terminate()
            inst.free()
        self.instances = {}
        shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self) -> "Master":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_system(
    system: System | CheckedSystem,
    port: ControllerPort | None = None,
    out_dir: str | Path | None = None,
    **kwargs: Any,
) -> RunResult:
    """Check, load, run and close in one call (see `Master.run` for ``kwargs``)."""
    with Master(system) as master:
        return master.run(port, out_dir=out_dir, **kwargs)


__all__ = ["Master", "run_system", "FmuFile"]  # FmuFile re-exported for convenience
