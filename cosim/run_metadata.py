"""The ``run.json`` contents of a master run (see `cosim.recording`).

FMU files with checksums and FMI versions, each instance's interface and how it is driven, start
values and parameters after initialisation, seeds, master settings and orders, algebraic loops and
their iteration counts, model-exchange solver statistics, timing, and the outcome: a failure (the
FMU instance, function, status, time, step and the FMU's own log) or a termination request (who
asked, where and when).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from cosim.master import Master
    from cosim.port import ControllerPort


def _package_version() -> str:
    try:
        from flexlink import __version__

        return __version__
    except ImportError:  # pragma: no cover
        return "unknown"


def run_metadata(
    master: "Master",
    port: "ControllerPort | None",
    n_steps: int,
    k: int,
    wall: float,
    failure: Exception | None,
    extra: dict[str, Any] | None,
) -> dict[str, Any]:
    """Build ``run.json`` for a run of ``master`` that made ``k`` of ``n_steps`` steps."""
    s = master.settings
    sysdef = master.checked.system
    fmus = {}
    for name, fmu in master.checked.files.items():
        drive = master.checked.drives[name]
        entry: dict[str, Any] = {
            "fmu": sysdef.components[name].fmu,
            "file": str(fmu.path),
            "model_name": fmu.model_name,
            "fmi_version": fmu.model_description.fmiVersion,
            "sha256": fmu.sha256,
            "interface": drive.interface,
            "start_values": master.checked.starts.get(name, {}),
            "parameters": getattr(master, "_parameters", {}).get(name, {}),
        }
        if drive.substeps > 1:
            entry["step_size"] = s.step_size / drive.substeps
        if name in master.me:
            entry["solver"] = master.me[name].describe()
        fmus[name] = entry
    seeds = {f"{n}.{v}": val for n, st in master.checked.starts.items() for v, val in st.items()
             if v == "seed" or v.endswith(".seed")}
    loops = []
    for loop in master.graph.loops:
        solver = master.loop_solvers[loop.members[0]]
        loops.append({
            "members": list(loop.members),
            "iterated": [f"{c.source} -> {c.target}" for c in loop.torn],
            "evaluations": solver.evaluations,
            "iterations": solver.iterations,
            "newton_iterations": solver.newton_iterations,
            "max_iterations_at_a_point": solver.max_iterations_at_a_point,
        })
    meta: dict[str, Any] = {
        "system": sysdef.name,
        "package_version": _package_version(),
        "master": {
            "algorithm": s.algorithm,
            "step_size": s.step_size,
            "start_time": s.start_time,
            "stop_time": s.start_time + n_steps * s.step_size,
            "record_every": s.record_every,
            "communication_order": master.graph.communication_order,
            "gauss_seidel_order": master.graph.gauss_seidel_order,
            "loops": s.loops,
            "engine": master.engine,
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
    if loops:
        meta["algebraic_loops"] = loops
    if failure is not None:
        if hasattr(failure, "fmu_log"):
            meta["failure"] = {
                "kind": "fmu", "instance": failure.instance, "function": failure.function,
                "status": failure.status, "time": failure.time, "step": failure.step, "fmu_log": failure.fmu_log,
            }
        else:
            kind = "loop" if hasattr(failure, "loop") else ("non-finite" if hasattr(failure, "variable") else "timeout")
            meta["failure"] = {"kind": kind, "time": getattr(failure, "time", None),
                               "step": getattr(failure, "step", None), "message": str(failure)}
            if kind == "loop":
                meta["failure"]["loop"] = failure.loop
            if kind == "non-finite":
                meta["failure"].update(instance=failure.instance, variable=failure.variable)
    if master.termination.requested:
        meta["termination"] = master.termination.as_dict()
        meta["stopped_at"] = master.termination.time
    if extra:
        meta.update(extra)
    return meta


__all__ = ["run_metadata"]
