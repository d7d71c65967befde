"""The fixed-step co-simulation master.

Per communication step k (t_k = t0 + k Ts):

1. **communication point** -- for every node of `DependencyGraph.communication_order` (FMUs whose
   outputs depend directly on a driven input, algebraic loops solved by iteration, and the
   controller port) in signal-flow order: set its inputs from the signal bus and read its outputs;
   the controller port gets the measured signals at t_k and returns the commands held over
   [t_k, t_k + Ts) (zero-order hold);
2. record (every ``record_every``-th point);
3. **step** -- Jacobi: set the inputs of all remaining FMUs, then step every FMU from the same
   t_k values and read its outputs; Gauss-Seidel: for each FMU in `gauss_seidel_order`: set its
   inputs from the newest bus values (outputs at t_{k+1} of the FMUs already stepped), step, read.
   A co-simulation FMU steps with fmiDoStep (N times per communication step when it runs at its
   own rate); a model-exchange FMU is integrated over the step by its own solver.

The signal bus (`cosim.signal_bus.SignalBus`) is one ctypes ``c_double`` array (numpy view
`Master.bus`) with a slot per used output value and per controller command; FMU Float64 outputs
are read into it in place. When an FMU asks to end the simulation the run ends cleanly at the
communication point it reached (`cosim.instance.Termination`).
"""

from __future__ import annotations

import logging
import math
import shutil
import time as _time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import CosimError, NonFiniteOutput, PortError, RunTimeout, StepError
from cosim.extraction_folders import new_extraction_folder, remove_stale_extraction_folders
from cosim.fmu_file import MODEL_EXCHANGE, FmuFile
from cosim.graph import DependencyGraph
from cosim.instance import CallFailed, FmuInstance, Termination
from cosim.kernel import CHUNK, DONE, EXCHANGE, NONFINITE, TERMINATED, KernelUnavailable, StepKernel
from cosim.kernel_build import kernel_setting
from cosim.loops import LoopError, LoopSolver
from cosim.me_link import MeLink
from cosim.port import ControllerPort
from cosim.recording import RunResult, check_recording_fits
from cosim.run_metadata import run_metadata
from cosim.schedule import Schedule, build_schedule, final_point_calls
from cosim.signal_bus import SignalBus
from cosim.system import CheckedSystem, System

logger = logging.getLogger(__name__)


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
    kernel : bool or None
        Run the communication steps in the C step kernel (`cosim.kernel`): True requires it, False
        runs the Python path (the reference, bit-identical), None (default) uses the kernel when it
        can be built (a C compiler is there) and the Python path otherwise; for None the
        environment variable ``FLEXLINK_KERNEL`` (``auto``, ``on``, ``off``) decides instead.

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
        kernel: bool | None = None,
    ) -> None:
        self.fmu_logging = fmu_logging
        #: run the steps in the C kernel (True), in Python (False), or the kernel when it can be built
        #: (None; ``$FLEXLINK_KERNEL`` = auto | on | off sets this default)
        self.kernel = kernel_setting(kernel)
        #: What ran the last `run`: ``"kernel"`` (the C step kernel) or ``"python"``.
        self.engine = ""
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
        remove_stale_extraction_folders()
        self._tmp = new_extraction_folder()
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
            drive = self.checked.drives[name]
            self.instances[name] = FmuInstance(name, fmu, folder, logging_on=self.fmu_logging,
                                               interface=drive.interface, shapes=self.checked.shapes.get(name))

    def _build(self) -> None:
        layout = SignalBus(self.checked)
        self.layout = layout
        self.slot = layout.slot
        self._bus_c = layout.bus_c
        self.bus = layout.bus
        self.command_names = layout.command_names
        self._cmd0 = layout.command_start
        self._sources = layout.sources
        self.termination = Termination()
        h = self.settings.step_size
        self.setters: dict[str, list[Callable[[float], None]]] = {}
        self.getters: dict[str, list[Callable[[float], None]]] = {}
        self.steppers: dict[str, Callable[[float], None]] = {}
        #: model-exchange instances and their integrators
        self.me: dict[str, MeLink] = {}
        bus64 = layout.bus64
        for name, inst in self.instances.items():
            drive = self.checked.drives[name]
            writes = layout.writes.get(name, {})
            self.getters[name] = [inst.make_getter(t, p, self._bus_c, bus64)
                                  for t, p in layout.reads.get(name, {}).items()]
            if drive.interface == MODEL_EXCHANGE:
                link = MeLink(inst, drive, h, self.termination, self.settings.start_time)
                self.me[name] = link
                self.setters[name] = link.make_setters(writes, self._bus_c, bus64)
                self.steppers[name] = link.stepper
            else:
                self.setters[name] = [inst.make_setter(t, p, self._bus_c, bus64) for t, p in writes.items()]
                self.steppers[name] = inst.make_stepper(h, self.termination, drive.substeps)
        self.loop_solvers: dict[str, LoopSolver] = {}
        for loop in self.graph.loops:
            calls = [f for m in loop.members for f in self.setters[m] + self.getters[m]]
            slots = []
            for c in loop.torn:
                first = layout.slot_of(c.source)
                slots.extend(range(first, first + self.instances[c.source.split(".", 1)[0]].size(
                    c.source.split(".", 1)[1])))
            solver = LoopSolver(loop.name, calls, self.bus, slots, self.settings.loop_tolerance)
            for m in loop.members:
                self.loop_solvers[m] = solver
        self.record_columns = layout.record_columns
        self._record_slots = layout.record_slots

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
        self.termination.clear()
        self.bus[:] = 0.0
        for name, inst in self.instances.items():
            inst.initialize(self.checked.starts.get(name, {}), s.start_time, s.stop_time)
        for name, link in self.me.items():
            link.start(s.start_time)
        for solver in set(self.loop_solvers.values()):
            solver.reset()
        for name in self.instances:
            for g in self.getters[name]:
                g(s.start_time)
        # every parameter's value after initialisation, for the run metadata
        self._parameters = {
            name: inst.read([v.name for v in inst.file.variables.values()
                             if v.causality in ("parameter", "structuralParameter")])
            for name, inst in self.instances.items()
        }
        self._runs += 1

    def _schedule(self, skip_redundant: bool) -> Schedule:
        """The call lists of one step (see `cosim.schedule.build_schedule`)."""
        return build_schedule(self.graph, list(self.instances), self.setters, self.getters, self.steppers,
                              self.loop_solvers, self._sources, self.settings.algorithm, skip_redundant)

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
        meas_slots = np.array([self.layout.slot_of(sysdef.measured[m]) for m in port.measured], dtype=np.intp)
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
        timeout: float | None = None,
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
            Skip FMI calls whose inputs cannot have changed (see `cosim.schedule.build_schedule`);
            False makes every call (the results are the same, a test checks it).
        timeout : float, optional
            Wall-clock limit [s], checked about 200 times per run between steps: past it the run
            stops with `cosim.errors.RunTimeout` (results so far saved). An FMU stuck inside one
            call is not interrupted in process (run it isolated for that).

        Returns
        -------
        RunResult
            When an FMU asked to terminate, ``result.termination`` says who and when and the data
            ends at the last communication point reached.

        Raises
        ------
        StepError
            An FMU failed; ``.result`` holds (and ``out_dir`` receives) the data up to the failure.
        LoopError
            An algebraic loop did not converge (``.result`` as for StepError).
        RunTimeout
            ``timeout`` passed (``.result`` as for StepError).
        """
        s = self.settings
        h = s.step_size
        span = (s.stop_time - s.start_time) if duration is None else float(duration)
        if not (math.isfinite(span) and span > 0.0):
            raise CosimError(f"duration {duration!r} must be a finite number of seconds > 0")
        if span > s.stop_time - s.start_time + 1e-9 * h:
            raise CosimError(
                f"duration {span} s exceeds the system's stop_time - start_time = "
                f"{s.stop_time - s.start_time} s (the FMUs are set up with that stop time); raise "
                "stop_time in the system"
            )
        n_steps = int(round(span / h))
        every = int(s.record_every)
        n_rows = n_steps // every + 2  # + a final row when an FMU terminates between grid rows
        check_recording_fits(n_rows, len(self._record_slots) + len(self.layout.exact_columns) + 1)
        meas_slots, cmd_slots, port = self._bind_port(port)
        exact = self.layout.exact_columns
        exact_slots = np.array([slot for _, slot, _ in exact], dtype=np.intp)
        rec, rec64 = self._buffers(n_rows, len(self._record_slots), len(exact))
        bus64 = np.frombuffer(self.layout.bus64.signed, dtype=np.int64) if exact else None
        times = s.start_time + np.arange(n_rows) * (every * h)
        bus = self.bus
        measured = np.zeros(len(meas_slots))
        commands = np.zeros(len(cmd_slots))
        cmd_contig = len(cmd_slots) > 0 and bool(np.all(np.diff(cmd_slots) == 1))
        c0 = int(cmd_slots[0]) if len(cmd_slots) else 0
        c1 = c0 + len(cmd_slots)
        plan = self._schedule(skip_redundant)
        full_before, full_after = plan.first_before, plan.first_after
        before, after, step_ops = plan.before, plan.after, plan.step_ops
        if port is not None:
            port.reset()
        exchange = port.exchange if port is not None else None
        rec_slots = self._record_slots
        termination = self.termination
        n_out = self._nan_outputs
        t0 = s.start_time
        k = 0
        t = t0
        row = 0
        report = max(1, n_steps // 200)
        failure: StepError | LoopError | RunTimeout | NonFiniteOutput | None = None
        other: BaseException | None = None
        # without a controller the kernel returns every `report` steps: progress, and Ctrl-C is seen
        kern = self._kernel_for(plan, rec, rec64, exact_slots, n_steps, every, port, meas_slots, measured,
                                cmd_slots, commands, report)
        self.engine = "python" if kern is None else "kernel"
        wall0 = _time.perf_counter()
        try:
            self._initialize()
            wall0 = _time.perf_counter()
            deadline = None if timeout is None else wall0 + float(timeout)
            watch = progress is not None or deadline is not None
            if kern is not None:
                K = kern.K
                advance = kern.advance
                while True:
                    code = advance()
                    if code == EXCHANGE:
                        exchange(K.t, measured, commands)
                        if watch and K.k % report == 0:
                            self._watch(progress, deadline, timeout, K.k, n_steps, K.t)
                        continue
                    k, t, row = kern.k, kern.t, kern.row
                    if code == CHUNK:
                        self._watch(progress, deadline, timeout, k, n_steps, t)
                        continue
                    if code == DONE:
                        break
                    if code == TERMINATED:
                        kern.record_termination()
                        row = self._final_point(t0 + k * h, k % every == 0, rec, rec64, bus64, exact_slots, times, row)
                        break
                    if code == NONFINITE:
                        raise self._non_finite(int(K.nan_slot), t, k)
                    raise kern.failure()
            while kern is None:  # the Python path (the reference of the kernel)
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
                if n_out and not np.isfinite(bus[:n_out]).all():
                    raise self._non_finite(int(np.flatnonzero(~np.isfinite(bus[:n_out]))[0]), t, k)
                if k % every == 0:
                    np.take(bus, rec_slots, out=rec[row])
                    if exact:
                        np.take(bus64, exact_slots, out=rec64[row])
                    row += 1
                if k >= n_steps:
                    break
                for f in step_ops:
                    f(t)
                k += 1
                if termination.requested:
                    row = self._final_point(t0 + k * h, k % every == 0, rec, rec64, bus64, exact_slots, times, row)
                    break
                if watch and k % report == 0:
                    self._watch(progress, deadline, timeout, k, n_steps, t)
        except BaseException as exc:
            if kern is not None:
                k, t, row = kern.k, kern.t, kern.row
            failure, other = self._failure(exc, t, k)
        wall = _time.perf_counter() - wall0
        if progress is not None and failure is None and other is None:
            progress(k, n_steps)
        result = RunResult(
            time=times[:row].copy(),
            columns=list(self.record_columns),
            data=rec[:row].copy(),
            metadata=run_metadata(self, port, n_steps, k, wall, failure, metadata),
            complete=failure is None and other is None,
            exact={self.record_columns[c]: (rec64[:row, j].view(np.uint64) if vtype == "UInt64"
                                            else rec64[:row, j]).copy()
                   for j, (c, _, vtype) in enumerate(exact)},
            column_types=dict(self.layout.column_types),
        )
        if termination.requested:
            result.termination = termination.as_dict()
        if self.settings.nan == "warn":
            self._warn_non_finite(result)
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

    def _buffers(self, rows: int, columns: int, columns64: int) -> tuple[np.ndarray, np.ndarray]:
        """The recording matrices of a run (float64 and the exact int64 columns); an isolated
        run's child puts them in shared memory (`cosim.isolation`)."""
        return np.zeros((rows, columns)), np.zeros((rows, columns64), dtype=np.int64)

    def _kernel_status(self) -> Any:
        """Memory for the kernel's state (None: private); see `_buffers`."""
        return None

    @staticmethod
    def _watch(progress: Callable[[int, int], None] | None, deadline: float | None, timeout: float | None,
               k: int, n_steps: int, t: float) -> None:
        """Between steps: report progress, enforce the wall-clock limit."""
        if progress is not None:
            progress(k, n_steps)
        if deadline is not None and _time.perf_counter() > deadline:
            raise RunTimeout(float(timeout), t, k)

    def _failure(self, exc: BaseException, t: float, k: int) -> tuple[StepError | LoopError | None,
                                                                      BaseException | None]:
        """(failure, other): an FMU or loop failure becomes a StepError / LoopError; anything else
        (a controller error, Ctrl-C ...) is re-raised after the results are saved."""
        if isinstance(exc, CallFailed):
            inst = self.instances[exc.instance]
            inst.failed_status = max(inst.failed_status, exc.status)
            failure = StepError(exc.instance, exc.function, exc.status, t, k, list(inst.log))
            logger.info("%s", failure)  # the exception carries it (the CLI prints it once)
            return failure, None
        if isinstance(exc, LoopError):
            exc.step = k
            logger.info("%s", exc)
            return exc, None
        if isinstance(exc, (RunTimeout, NonFiniteOutput)):
            logger.info("%s", exc)
            return exc, None
        return None, exc

    @property
    def _nan_outputs(self) -> int:
        """Bus slots checked for non-finite values at every point (the FMU outputs), 0: no check."""
        return self.layout.command_start if self.settings.nan == "error" else 0

    def _non_finite(self, slot: int, t: float, k: int) -> NonFiniteOutput:
        inst, var = self.layout.name_of_slot(slot)
        return NonFiniteOutput(inst, var, float(self.bus[slot]), t, k)

    def _warn_non_finite(self, result: RunResult) -> None:
        """``nan = "warn"``: name each recorded column that holds non-finite values, once."""
        bad = ~np.isfinite(result.data)
        if not bad.any():
            return
        first = {}
        for j in np.flatnonzero(bad.any(axis=0)):
            i = int(np.argmax(bad[:, j]))
            first[result.columns[j]] = float(result.time[i])
            logger.warning("non-finite values in '%s' from t = %.6g s (nan = \"warn\")", result.columns[j],
                           result.time[i])
        result.metadata["non_finite"] = first

    def _kernel_for(self, plan: Schedule, rec: np.ndarray, rec64: np.ndarray, exact_slots: np.ndarray,
                    n_steps: int, every: int, port: ControllerPort | None, meas_slots: np.ndarray,
                    measured: np.ndarray, cmd_slots: np.ndarray, commands: np.ndarray,
                    report: int) -> StepKernel | None:
        """The C kernel for this run, or None for the Python path (``kernel=False``, or no kernel
        could be built with ``kernel=None``)."""
        if self.kernel is False:
            return None
        try:
            bus64 = np.frombuffer(self.layout.bus64.signed, dtype=np.int64) if self.layout.bus64 else None
            ports = None
            if port is not None:
                ports = (meas_slots.astype(np.int64), measured, cmd_slots.astype(np.int64), commands)
            return StepKernel(plan, self.bus, bus64, self.termination, self.settings.start_time,
                              self.settings.step_size, n_steps, every, rec, rec64,
                              self._record_slots.astype(np.int64), exact_slots.astype(np.int64), ports,
                              max_steps=report, nan_outputs=self._nan_outputs, status=self._kernel_status())
        except KernelUnavailable as exc:
            if self.kernel is True:
                raise
            logger.warning("the C step kernel is not available (%s); running the Python path", exc)
            self.kernel = False
            return None

    def _final_point(self, t: float, on_grid: bool, rec: np.ndarray, rec64: np.ndarray, bus64: Any,
                     exact_slots: np.ndarray, times: np.ndarray, row: int) -> int:
        """After a termination request during the step to ``t``: bring every output to ``t``
        (without the controller) and record a last row when the FMU reached ``t``."""
        term = self.termination
        if term.time < t - 1e-9 * self.settings.step_size:
            logger.info("FMU '%s' stopped at t = %.9g s, before the communication point %.9g s: the "
                        "results end at the previous point", term.instance, term.time, t)
            return row
        for f in final_point_calls(self.graph, self.setters, self.getters, term.instance):
            f(t)
        del on_grid  # the last point is recorded even off the recording grid
        np.take(self.bus, self._record_slots, out=rec[row])
        if bus64 is not None:
            np.take(bus64, exact_slots, out=rec64[row])
        times[row] = t
        return row + 1

    # -- teardown -------------------------------------------------------------------------------
    def use_start_values(self, system: System) -> None:
        """Take the start values of ``system`` for the next `run` (applied after its reset).

        ``system`` must be the loaded system with other start values only (same FMU files,
        connections and port mapping), e.g. one point of a campaign sweep; its values are
        checked against the loaded FMUs exactly as at construction.
        """
        checked = CheckedSystem(system, self.checked.files)
        checked.validate()
        if checked.shapes != self.checked.shapes:
            raise CosimError(
                f"system '{system.name}': these start values change structural parameters and with them "
                "the shapes of array variables; create a new Master for them"
            )
        self.checked.starts = checked.starts

    def close(self) -> None:
        """Terminate and free every instance and delete the extracted FMUs."""
        for link in getattr(self, "me", {}).values():
            link.close()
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
