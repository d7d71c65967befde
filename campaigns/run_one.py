"""One campaign run: build the system and the law from the parameters, run, measure, judge.

`execute_run` is what every executor calls (in a worker process). FMUs are loaded once per worker:
a `cosim.master.Master` is cached per system shape (robot, FMI version, Ts, duration, hook) and
reused for every run of that shape -- `Master.run` resets the instances before each rerun, and
the run's start values are swapped in by re-validating the system against the already opened FMU
files (no extraction, no instantiation).
"""

from __future__ import annotations

import importlib
import logging
import mmap
import os
import socket
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from campaigns.errors import CampaignSpecError
from campaigns.metrics import metrics_1dof, metrics_2dof
from campaigns.parameters import RunSetup, build_setup
from campaigns.verdicts import design_verdicts

logger = logging.getLogger(__name__)

SYSTEMS = {"2dof": "flexlink2dof", "1dof": "flexlink1dof"}
#: Law signals recorded beside the FMU outputs (per robot).
LAW_SIGNALS = {"2dof": ("u_hat1", "u_hat2", "phi1_ref", "phi2_ref"), "1dof": ("stage", "theta_l_ref")}
#: FMU outputs the metrics need (added to the built-in system's recording).
RECORDED = {"2dof": ("plant.phi1", "plant.phi2", "amp1.saturated", "amp2.saturated"),
            "1dof": ("plant.theta_l", "plant.Gamma_c", "plant.F_contact", "plant.in_contact",
                     "plant.contact_count", "amp.saturated")}
#: The MotorAmplifier FMU's default saturation [V] (its ``V_s`` start value when a system sets none).
AMPLIFIER_DEFAULT_VS = 10.0
#: Link length of the built-in plants [m] (FMU defaults; both papers: 0.505 m).
LINK_LENGTH = 0.505

#: Masters (loaded FMU sets) kept per worker process.
MAX_CACHED_MASTERS = 8
_MASTERS: dict[tuple, Any] = {}
#: Controller processes (lock-step links) kept per worker process, by law configuration.
_PROCESS_PORTS: dict[tuple, Any] = {}


def preload() -> None:
    """Import what a run needs (fmpy, the master, the control laws and their design tools).

    A fresh worker process otherwise pays these imports (about 2 s, mostly python-control and
    scipy.signal) inside its first run; the executors call this once per worker when it starts
    (local pool initializer, Dask ``client.run``), in parallel on all workers. FMUs are not opened
    here: that happens on the first run of each system shape (`_master_for`).
    """
    import fmpy  # noqa: F401, PLC0415

    import campaigns.metrics  # noqa: F401, PLC0415
    import campaigns.verdicts  # noqa: F401, PLC0415
    import controller.analysis.stability  # noqa: F401, PLC0415
    import controller.registry  # noqa: F401, PLC0415
    import cosim.builtin  # noqa: F401, PLC0415
    import cosim.master  # noqa: F401, PLC0415


def make_trajectory(setup: RunSetup) -> Any:
    """The rest-to-rest tip trajectory of the run (`controller.trajectory.RestToRestTrajectory`)."""
    from controller.trajectory import RestToRestTrajectory  # noqa: PLC0415

    tr = setup.trajectory
    if setup.robot == "2dof":
        return RestToRestTrajectory((0.0, 0.0), [((tr["target1"], tr["target2"]), tr["move_start"],
                                                  tr["move_duration"])])
    return RestToRestTrajectory((0.0,), [((tr["target1"],), tr["move_start"], tr["move_duration"])])


def make_run_law(setup: RunSetup) -> Any:
    """The control law of the run (`controller.registry.make_law` with the run's overrides)."""
    from controller.registry import make_law  # noqa: PLC0415

    return make_law(setup.controller, robot=setup.robot, sample_time=setup.Ts, trajectory=make_trajectory(setup),
                    **setup.law)


def build_system(setup: RunSetup, fmi: int = 2, hook: str = "", params: dict[str, Any] | None = None) -> Any:
    """The `cosim.system.System` of the run (built-in system + start values + optional hook)."""
    from cosim.builtin import builtin_system  # noqa: PLC0415

    system = builtin_system(SYSTEMS[setup.robot], fmi=fmi)
    system.settings.step_size = setup.Ts
    system.settings.stop_time = setup.duration
    system.settings.record_every = 1
    system.record(*RECORDED[setup.robot])
    for ref, value in setup.starts.items():
        system.set_start(ref, value)
    if hook:
        resolve_hook(hook)(system, dict(params or {}))
    return system


def resolve_hook(hook: str, where: str = "") -> Any:
    """Import ``"module:function"``.

    Raises
    ------
    HookImportError
        The module or the function cannot be imported (the message says what to fix).
    """
    mod, _, func = hook.partition(":")
    try:
        fn = getattr(importlib.import_module(mod), func)
    except (ImportError, AttributeError) as exc:
        prefix = f"{where}: " if where else ""
        raise HookImportError(f"{prefix}system_hook {hook!r} cannot be imported on {socket.gethostname()} "
                              f"({type(exc).__name__}: {exc}); make module '{mod}' importable (PYTHONPATH) on "
                              "every worker") from exc
    if not callable(fn):
        raise HookImportError(f"system_hook {hook!r} is not a function")
    return fn


_CLEANUP_REGISTERED = [False]


def _register_cleanup() -> None:
    """Close the cached masters and controller processes when this process exits.

    ``atexit`` for ordinary processes (inline runs, Dask workers) and a multiprocessing finaliser
    for pool workers (which leave through ``os._exit`` after running the finalisers).
    """
    if _CLEANUP_REGISTERED[0]:
        return
    import atexit  # noqa: PLC0415
    from multiprocessing import util  # noqa: PLC0415

    atexit.register(close_masters)
    util.Finalize(None, close_masters, exitpriority=10)
    _CLEANUP_REGISTERED[0] = True


def _master_for(system: Any, key: tuple) -> Any:
    from cosim.master import Master  # noqa: PLC0415

    _register_cleanup()
    master = _MASTERS.get(key)
    if master is None:
        while len(_MASTERS) >= MAX_CACHED_MASTERS:      # e.g. a Ts sweep: free the oldest shape
            _MASTERS.pop(next(iter(_MASTERS))).close()
        master = Master(system)
        _MASTERS[key] = master
        return master
    master.use_start_values(system)  # checked, applied by the next Master.run after its reset
    return master


def close_masters() -> None:
    """Free every cached master and close every controller process (end of a worker)."""
    for m in _MASTERS.values():
        m.close()
    _MASTERS.clear()
    for port in _PROCESS_PORTS.values():
        port.close()
    _PROCESS_PORTS.clear()


def _process_port(setup: RunSetup) -> Any:
    """A `hil.lockstep.LockstepPort` to a controller process serving the run's law (cached).

    One controller process per law configuration and worker; `Master.run` resets the law in its
    process before each run. The process builds the law with the registry's default trajectory,
    which `campaigns.spec` enforces for ``controller_process`` campaigns.
    """
    from hil.lockstep import LockstepPort  # noqa: PLC0415 (optional layer)

    key = (setup.controller, setup.robot, setup.Ts, tuple(sorted((k, repr(v)) for k, v in setup.law.items())))
    _register_cleanup()
    port = _PROCESS_PORTS.get(key)
    if port is None:
        sock = Path(tempfile.gettempdir()) / f"flexlink-campaign-{os.getpid()}-{len(_PROCESS_PORTS)}.sock"
        port = LockstepPort(sock, controller=setup.controller, params=setup.law, robot=setup.robot,
                            sample_time=setup.Ts, timeout=30.0)
        _PROCESS_PORTS[key] = port
    return port


def remove_stale_sockets() -> None:
    """Remove the controller-process sockets (`_process_port`) of run processes that are gone."""
    from campaigns.storage import pid_alive  # noqa: PLC0415

    for sock in Path(tempfile.gettempdir()).glob("flexlink-campaign-*-*.sock"):
        pid = sock.name.split("-")[2]
        if pid.isdigit() and not pid_alive(int(pid)):
            try:
                sock.unlink()
            except OSError:
                pass


def _drop_process_port(port: Any) -> None:
    for key, p in list(_PROCESS_PORTS.items()):
        if p is port:
            del _PROCESS_PORTS[key]
            try:
                p.close()
            except Exception:  # noqa: BLE001
                pass


class RecordingLawPort:
    """`cosim.port.LawPort` that also records some of the law's internal signals per step."""

    def __init__(self, law: Any, signals: tuple[str, ...], n: int, shared: bool = False) -> None:
        self.law = law
        self.measured = tuple(law.measured)
        self.commands = tuple(law.commands)
        self.sample_time = float(law.sample_time)
        self.names = tuple(s for s in signals if s in law.signals())
        if shared:     # anonymous shared memory: a forked child (isolated run) writes, this process reads
            buf = mmap.mmap(-1, max(8, n * len(self.names) * 8))
            self.data = np.frombuffer(buf, dtype=np.float64, count=n * len(self.names)).reshape(n, len(self.names))
            self.data[:] = np.nan
        else:
            self.data = np.full((n, len(self.names)), np.nan)
        self._k = 0

    def reset(self) -> None:
        """Reset the law and the record."""
        self.law.reset()
        self._k = 0

    def exchange(self, t: float, measured: np.ndarray, out: np.ndarray) -> None:
        """Step the law, then store its signals."""
        self.law.step(t, measured, out)
        k = self._k
        if k < self.data.shape[0]:
            sig = self.law.signals()
            row = self.data[k]
            for j, name in enumerate(self.names):
                row[j] = sig[name]
        self._k = k + 1

    def close(self) -> None:
        """Nothing to release."""


class HookImportError(CampaignSpecError):
    """A worker cannot import the campaign's ``system_hook`` (an infrastructure failure: retried on resume)."""


def execute_run(task: dict[str, Any]) -> dict[str, Any]:
    """Run one task and return its result row (never raises for a failing run).

    Parameters
    ----------
    task : dict
        ``run_id``, ``index``, ``repeat``, ``params`` and ``options``: ``fmi``, ``hook``,
        ``record`` (`campaigns.series.RecordMode` value), ``store`` (a store URL the worker writes
        the series to itself; absent: the series go back in the row as ``_series`` bytes for the
        client to write), ``timeout`` (wall-clock limit of the stepping [s]), ``isolated`` (run the
        FMUs in a child process: `cosim.isolation.run_isolated`), ``controller_process``.

    Returns
    -------
    dict
        ``run_id``, ``index``, ``repeat``, every parameter, the metrics, the verdicts, ``status``
        (``ok`` / ``diverged`` / ``failed`` / ``timeout``), ``failure`` (``model``, ``timeout``,
        ``infrastructure`` or ""), ``error``, ``wall_s``, versions, FMU checksums, ``series_bytes``.
    """
    from cosim.errors import NonFiniteOutput, RunTimeout, StepError  # noqa: PLC0415

    opts = task.get("options", {})
    params = task["params"]
    row: dict[str, Any] = {"run_id": task["run_id"], "index": task["index"], "repeat": task["repeat"]}
    row.update({f"p.{k}": v for k, v in params.items()})
    t0 = time.perf_counter()
    result = None
    port: Any = None
    try:
        setup = build_setup(params)
        fmi = int(opts.get("fmi", 2))
        hook = str(opts.get("hook", ""))
        system = build_system(setup, fmi, hook, params)
        key = (setup.robot, fmi, setup.Ts, setup.duration, hook, tuple(sorted(system.components)))
        n = int(round(setup.duration / setup.Ts)) + 1
        in_process = not opts.get("controller_process", False)
        isolated = bool(opts.get("isolated", False))
        timeout = opts.get("timeout")
        master = None
        if in_process:
            port = RecordingLawPort(make_run_law(setup), LAW_SIGNALS[setup.robot], n, shared=isolated)
        elif not isolated:
            port = _process_port(setup)
        error, status, failure = "", "", ""
        try:
            if isolated:
                result = _run_isolated(system, setup, port, timeout)
            else:
                master = _master_for(system, key)
                result = master.run(port, duration=setup.duration, timeout=timeout)
        except (StepError, RunTimeout, NonFiniteOutput) as exc:
            result = exc.result
            error = f"{type(exc).__name__}: {exc}"
            status, failure = (("timeout", "timeout") if isinstance(exc, RunTimeout) else
                               ("diverged", "") if isinstance(exc, NonFiniteOutput) else ("failed", "model"))
            if master is not None:
                _MASTERS.pop(key, None)   # a failed or interrupted instance may not be reusable
                try:
                    master.close()
                except Exception:  # noqa: BLE001
                    pass
        except Exception as exc:
            if not in_process and port is not None:
                _drop_process_port(port)
            if not _law_stopped(exc):
                raise
            # the law gave up mid-run (e.g. an unreachable deflection): the loop diverged
            if master is not None:
                row.update(_versions({"fmus": {n: {"model_name": f.model_name, "sha256": f.sha256}
                                               for n, f in master.checked.files.items()}}))
            row.update(status="diverged", diverged=True, failure="",
                       error=f"control law stopped: {type(exc).__name__}: {exc}")
            row.update(design_verdicts(setup, _env_of(setup)))
            return _finish(row, t0)
        data = _columns(result, port if in_process else None, setup)
        row.update(_versions(result.metadata))
        if status:
            row.update(status=status, failure=failure, error=error)
            if status == "diverged":
                row["diverged"] = True
        else:
            row.update(compute_metrics(setup, data, amplifier_limit(system)))
            row["status"] = "diverged" if row.get("diverged") else "ok"
            row["failure"] = ""
            row["error"] = ""
        row.update(design_verdicts(setup, _env_of(setup)))
        _store_series(row, task, result, data, port.names if in_process else (), params)
    except HookImportError as exc:
        logger.error("run %s: %s", task["run_id"], exc)
        row.update(status="failed", failure="infrastructure", error=f"{type(exc).__name__}: {exc}")
    except Exception as exc:  # noqa: BLE001 (one failing run must not stop the campaign)
        logger.error("run %s failed: %s", task["run_id"], exc)
        row.update(status="failed", failure="model", error=f"{type(exc).__name__}: {exc}")
        logger.debug("%s", traceback.format_exc())
    return _finish(row, t0)


def _finish(row: dict[str, Any], t0: float) -> dict[str, Any]:
    row.setdefault("series_bytes", 0)
    row["wall_s"] = time.perf_counter() - t0
    row["pid"] = os.getpid()
    return row


def _run_isolated(system: Any, setup: RunSetup, port: Any, timeout: float | None) -> Any:
    """The run with its FMUs in a child process (`cosim.isolation.run_isolated`): a crashing FMU
    becomes a `cosim.errors.StepError` naming it, an FMU stuck in a call is killed at ``timeout``.
    The law runs in the child too; its signals come back through the port's shared memory."""
    from cosim.isolation import run_isolated  # noqa: PLC0415

    def factory(_system: Any) -> Any:
        from campaigns.pool import die_with_parent  # noqa: PLC0415

        die_with_parent(os.getppid(), pdeathsig=True)
        return port if port is not None else _process_port(setup)

    return run_isolated(system, factory, duration=setup.duration, timeout=timeout)


def _columns(result: Any, port: RecordingLawPort | None, setup: RunSetup) -> dict[str, np.ndarray]:
    """Every recorded column of a run at full precision (FMU outputs, the law's signals)."""
    data = {c: result.data[:, i] for i, c in enumerate(result.columns)}
    data["time"] = result.time
    m = len(result.time)
    if port is not None:
        for j, name in enumerate(port.names):
            data[name] = port.data[:m, j]
    else:                                # no law signals over the link: the reference is the trajectory's
        ref = make_trajectory(setup).evaluate(result.time)[:, 0, :]
        if setup.robot == "2dof":
            data["phi1_ref"], data["phi2_ref"] = ref[:, 0], ref[:, 1]
        else:
            data["theta_l_ref"] = ref[:, 0]
    return data


def _store_series(row: dict[str, Any], task: dict[str, Any], result: Any, data: dict[str, np.ndarray],
                  law_names: tuple[str, ...], params: dict[str, Any]) -> None:
    """Encode the run's series per the record mode (after the metrics: they saw full precision);
    write them to a shared store, or hand the bytes back in ``row["_series"]``."""
    from campaigns.series import RecordMode, encode  # noqa: PLC0415

    opts = task.get("options", {})
    mode = RecordMode.parse(opts.get("record", True))
    if not mode.stores or result is None:
        return
    source = {c: result.exact.get(c, data[c]) for c in result.columns}
    source.update({f"law.{n}": data[n] for n in law_names})
    if mode.kind == "columns":
        missing = [c for c in mode.columns if c not in source]
        if missing:
            raise CampaignSpecError(f"record lists {missing} which this run does not record; recorded: "
                                    f"{', '.join(source)}")
        source = {c: source[c] for c in mode.columns}
    every = mode.step(len(result.time))
    meta = dict(result.metadata)
    meta["campaign_params"] = params
    meta["complete"] = bool(result.complete)
    if result.column_types:
        meta["column_types"] = dict(result.column_types)
    blob = encode(result.time[::every], {c: v[::every] for c, v in source.items()}, meta, every)
    row["series_bytes"] = len(blob)
    store = opts.get("store")
    if store:
        from campaigns.store import ResultsStore  # noqa: PLC0415
        from campaigns.storage import Location  # noqa: PLC0415

        Location(store).write_atomic(ResultsStore.series_name(task["run_id"]), blob)
    else:
        row["_series"] = blob


def _env_of(setup: RunSetup) -> tuple[float, float]:
    """The environment (K, v) the 1-DOF verdict must cover (the plant FMU's defaults: Table 3 row 3)."""
    env = (float(setup.starts.get("plant.K_env", 8.48)), float(setup.starts.get("plant.v_env", 0.18)))
    if "plant.impedance_table" in setup.starts:   # the box must hold every row of the table
        from campaigns.parameters import TABLE3  # noqa: PLC0415

        env = (max(k for _, k, _ in TABLE3), max(v for _, _, v in TABLE3))
    if setup.starts.get("plant.env_enabled") is False:
        env = (0.0, 0.0)
    return env


def amplifier_limit(system: Any) -> float | None:
    """The saturation ``V_s`` [V] of the system's amplifiers (start values, else the FMU default)."""
    limits = []
    for name in ("amp1", "amp2", "amp"):
        comp = system.components.get(name)
        if comp is not None:
            limits.append(float(comp.start.get("V_s", AMPLIFIER_DEFAULT_VS)))
    return min(limits) if limits else None


def compute_metrics(setup: RunSetup, data: dict[str, np.ndarray], v_s: float | None = None) -> dict[str, Any]:
    """Metrics of the run (`campaigns.metrics`) from its recorded columns and law signals.

    ``v_s``: the amplifiers' saturation (`amplifier_limit`), so that commands the controller
    clipped at the limit count as saturated.
    """
    ss = setup.ss_window
    dt = setup.Ts
    tr = setup.trajectory
    move = (tr["move_start"], tr["move_start"] + tr["move_duration"])
    if setup.robot == "2dof":
        ref = np.column_stack([data["phi1_ref"], data["phi2_ref"]])
        return metrics_2dof(data, ref=ref, targets=((0.0, 0.0), (tr["target1"], tr["target2"])), move=move,
                            l=LINK_LENGTH, ss_window=ss, ramp=setup.ramp, dt=dt, v_s=v_s)
    torque_ref = float(setup.law.get("torque_ref", 0.1))
    return metrics_1dof(data, ref=data["theta_l_ref"], torque_ref=torque_ref, l=LINK_LENGTH, ss_window=ss,
                        ramp=setup.ramp, dt=dt, v_s=v_s)


def _versions(meta: dict[str, Any]) -> dict[str, Any]:
    fmus = meta.get("fmus", {})
    sums = sorted({f"{v.get('model_name')}:{str(v.get('sha256', ''))[:12]}" for v in fmus.values()})
    return {"package_version": meta.get("package_version", "unknown"), "fmu_checksums": " ".join(sums),
            "numpy_version": np.__version__}


def _law_stopped(exc: BaseException) -> bool:
    """Whether ``exc`` means the control law itself gave up (in process or in its own process)."""
    from controller.errors import ControllerError  # noqa: PLC0415

    if isinstance(exc, ControllerError):
        return True
    try:
        from hil.lockstep import ControllerFailed  # noqa: PLC0415
    except ImportError:  # pragma: no cover
        return False
    return isinstance(exc, ControllerFailed)
