"""Our SSP export runs in three other masters -- libcosimpy (libcosim), ecospy (ecos) and fmpy.ssp --
and their numbers equal our master's open-loop run once each tool's coupling delay is accounted for.

Each third-party run is a subprocess (a crash inside a third-party master is a test failure, not
a dead pytest; libcosimpy crashes on FMI 3 FMUs). The script prints, per communication point
t_1 ... t_N (the values each tool reports after each step), the variables asked for.

The delays (``docs/systems.md``, "Other formats"), as "the tool's value at t_k equals ours at
t_(k-d)", with DF = an output that depends directly on a connected input (the sensors):

* ecos: d = 0 (it re-reads direct-feedthrough outputs after moving the connection values);
* libcosim: d = 0, DF outputs d = 1 (connection values are moved before each step and the
  outputs are read after it, not re-evaluated: a sensor reports what it computed from the plant
  output of the previous point);
* fmpy.ssp: d = 1, DF outputs d = 2 (every connected input starts at 0.0 and connection values
  are moved after all FMUs stepped, so each connection adds one step; the plant is at rest and
  held by static friction over its zero-torque first step); fmpy's first DF row, computed from
  those zero inputs, is left out.

`python tests/cosim/test_ssp_tools.py` prints the agreement table.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from cosim.builtin import builtin_system
from cosim.graph import DependencyGraph
from cosim.master import Master
from cosim.port import OpenLoopPort
from cosim.ssp import PARAMETER_SET_NAME, export_ssp

pytest.importorskip("fmus")

#: (system, FMI version, steps) exported and run; the held commands move both robots.
CASES = [("flexlink1dof", 2, 500), ("flexlink2dof", 2, 400), ("flexlink1dof", 3, 500), ("flexlink2dof", 3, 400)]
COMMANDS = {"flexlink1dof": {"q": 0.6}, "flexlink2dof": {"q1": 0.6, "q2": -0.3}}
TOOLS = {"libcosim": (2,), "ecos": (2, 3), "fmpy": (2,)}
TOLERANCE = 1e-9

TOOL_SCRIPT = textwrap.dedent('''
    import json, sys, zipfile
    tool, ssp, n, h = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    refs, kinds, inputs = json.loads(sys.argv[5]), json.loads(sys.argv[6]), json.loads(sys.argv[7])
    times, rows = [], []
    if tool == "libcosim":
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
        log_output_level(CosimLogLevel.ERROR)
        ex = CosimExecution.from_ssp_file(ssp)          # step size from the osp:FixedStepAlgorithm annotation
        observer = CosimObserver.create_last_value()
        ex.add_observer(observer)
        index = {s.name.decode(): s.index for s in ex.slave_infos()}
        read = {"real": observer.last_real_values, "integer": observer.last_integer_values,
                "bool": observer.last_boolean_values}
        where = []
        for ref in refs:
            inst, var = ref.split(".", 1)
            found = {v.name.decode(): v.reference for v in ex.slave_variables(index[inst])}
            where.append((index[inst], found[var], read[kinds[ref]]))
        for _ in range(n):
            assert ex.step()
            times.append(ex.status().current_time * 1e-9)
            rows.append([float(get(i, [vr])[0]) for i, vr, get in where])
    elif tool == "ecos":
        from ecospy import EcosSimulation
        with EcosSimulation(ssp_path=ssp, step_size=h) as sim:
            sim.init(parameter_set=sys.argv[8])
            get = {"real": sim.get_real, "integer": sim.get_integer, "bool": sim.get_bool}
            for _ in range(n):
                sim.step(1)
                times.append(sim.get_time())
                rows.append([float(get[kinds[r]](r.replace(".", "::", 1))) for r in refs])
            sim.terminate()
    else:
        import math
        from fmpy.ssp.simulation import simulate_ssp
        from fmpy.ssp.ssd import read_ssv
        with zipfile.ZipFile(ssp) as zf:
            ssv = [m for m in zf.namelist() if m.endswith(".ssv")][0]
        functions = {name: (lambda t, a=a, w=w, c=c: a * math.sin(w * t) + c) for name, (a, w, c) in inputs.items()}
        result = simulate_ssp(ssp, stop_time=(n - 0.5) * h, step_size=h, parameter_set=read_ssv(ssp, resource=ssv),
                              input=functions)
        times = [float(t) + h for t in result["time"]]  # fmpy labels each row with the start of its step
        rows = [[float(row[r]) for r in refs] for row in result]
    print(json.dumps({"time": times, "values": rows}))
''')


def run_tool(tool: str, ssp: Path, n: int, h: float, refs: list[str], kinds: dict[str, str],
             inputs: dict[str, tuple[float, float, float]] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(time, values) of ``tool`` running ``ssp`` for ``n`` steps, in a subprocess."""
    args = [sys.executable, "-c", TOOL_SCRIPT, tool, str(ssp), str(n), repr(h), json.dumps(refs), json.dumps(kinds),
            json.dumps(inputs or {}), PARAMETER_SET_NAME]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{tool} exited with {proc.returncode}:\n{proc.stderr[-3000:]}"
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    return np.array(data["time"]), np.array(data["values"], dtype=float)


def delays(tool: str, df: bool) -> tuple[int, int]:
    """(shift d, leading rows left out) of one variable in ``tool`` (module docstring)."""
    return {"ecos": (0, 0), "libcosim": (1 if df else 0, 0), "fmpy": (2 if df else 1, 1 if df else 0)}[tool]


def compare(tool: str, ours: np.ndarray, theirs: np.ndarray, df: list[bool]) -> np.ndarray:
    """Max |theirs(t_k) - ours(t_(k-d))| per variable; ``ours`` has rows t_0 ... t_N, ``theirs`` t_1 ... t_N."""
    errors = []
    for j, is_df in enumerate(df):
        d, skip = delays(tool, is_df)
        k = np.arange(1, len(theirs) + 1)
        keep = (k - d >= 0) & (k > skip)
        errors.append(np.abs(theirs[keep, j] - ours[k[keep] - d, j]).max())
    return np.array(errors)


def reference(name: str, fmi: int, n: int):
    """Our master's open-loop run (commands held), the compared variables, their kinds and DF flags."""
    s = builtin_system(name, fmi=fmi)
    refs = list(dict.fromkeys([*s.recorded, *s.measured.values()]))
    s.record(*refs)
    checked = s.check()
    graph = DependencyGraph(checked)
    kinds = {r: {"Float64": "real", "Boolean": "bool"}.get(checked.signal(r, "x").info.type, "integer") for r in refs}
    df = [graph.depends_on_driven(*r.split(".", 1)) for r in refs]
    held = COMMANDS[name]
    with Master(s) as master:
        result = master.run(OpenLoopPort(list(held), lambda t: list(held.values()), list(s.measured)),
                            duration=n * s.settings.step_size)
    ours = np.column_stack([result[r] for r in refs])
    return s, refs, kinds, df, ours


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = {}
    folder = tmp_path_factory.mktemp("ssp-tools")
    for name, fmi, n in CASES:
        s, refs, kinds, df, ours = reference(name, fmi, n)
        path = export_ssp(s, folder / f"{name}-fmi{fmi}-open-loop.ssp", open_loop=True, commands=COMMANDS[name])
        out[(name, fmi)] = (path, s, refs, kinds, df, ours, n)
    return out


@pytest.mark.parametrize("tool, name, fmi", [(tool, name, fmi) for tool, versions in TOOLS.items()
                                             for name, fmi, _ in CASES if fmi in versions])
def test_third_party_master_runs_the_export_like_ours(exported, tool, name, fmi):
    pytest.importorskip({"libcosim": "libcosimpy", "ecos": "ecospy", "fmpy": "fmpy"}[tool])
    path, s, refs, kinds, df, ours, n = exported[(name, fmi)]
    h = s.settings.step_size
    time, theirs = run_tool(tool, path, n, h, refs, kinds)
    assert len(time) == n and abs(time[-1] - n * h) < 1e-9
    errors = compare(tool, ours, theirs, df)
    worst = int(np.argmax(errors))
    assert errors.max() <= TOLERANCE, f"{tool} {name} FMI {fmi}: {refs[worst]} differs by {errors[worst]:.3g}"
    moving = [r for r in refs if r.startswith("plant.theta")]
    assert all(np.ptp(ours[:, refs.index(r)]) > 1e-3 for r in moving), "the robot must move"
    # the start values reached the tool: the held command and a non-default parameter
    assert np.abs(theirs[:, refs.index([r for r in refs if r.endswith(".tau")][0])]).max() > 0.05


def test_fmpy_drives_the_controller_connectors(tmp_path):
    """The default export keeps the controller signals as the system's connectors: fmpy.ssp drives
    them with ``input=`` (two connections from the command to the plant: two steps)."""
    s = builtin_system("flexlink2dof", fmi=2)
    n, h = 400, s.settings.step_size
    waves = {"q1": (0.8, 3.0, 0.2), "q2": (0.4, 2.0, -0.3)}
    path = export_ssp(s, tmp_path / "robot.ssp")
    refs = ["plant.theta1", "plant.phi2", "sg1.Gamma_meas", "enc2.theta_meas", *s.measured]
    graph = DependencyGraph(s.check())
    df = [r in s.measured or graph.depends_on_driven(*r.split(".", 1)) for r in refs]

    def delayed(t: float) -> list[float]:   # the commands fmpy's plant sees: two steps late, 0 before
        if t < 2 * h - 1e-12:
            return [0.0, 0.0]
        return [a * np.sin(w * (t - 2 * h)) + c for a, w, c in waves.values()]

    with Master(s) as master:
        r = master.run(OpenLoopPort(["q1", "q2"], delayed, list(s.measured)), duration=n * h)
    ours = np.column_stack([r[s.measured.get(x, x)] for x in refs])
    _, theirs = run_tool("fmpy", path, n, h, refs, {x: "real" for x in refs}, waves)
    errors = []
    for j, is_df in enumerate(df):
        d = 1 if is_df else 0
        errors.append(np.abs(theirs[1:, j] - ours[2 - d:n + 1 - d, j]).max())
    assert max(errors) <= TOLERANCE, dict(zip(refs, errors))
    assert np.ptp(ours[:, 0]) > 0.01


def agreement_table() -> list[str]:
    """One line per tool, system and FMI version: the max abs difference after the documented shift."""
    import tempfile

    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, fmi, n in CASES:
            s, refs, kinds, df, ours = reference(name, fmi, n)
            path = export_ssp(s, Path(tmp) / f"{name}-{fmi}.ssp", open_loop=True, commands=COMMANDS[name])
            for tool, versions in TOOLS.items():
                if fmi not in versions:
                    continue
                _, theirs = run_tool(tool, path, n, s.settings.step_size, refs, kinds)
                err = compare(tool, ours, theirs, df)
                lines.append(f"{tool:9s} {name} FMI {fmi}: max |diff| = {err.max():.2e} over {len(refs)} variables, "
                             f"{n} steps")
    return lines


if __name__ == "__main__":  # pragma: no cover
    print("\n".join(agreement_table()))
