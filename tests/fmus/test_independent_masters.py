"""Every built FMU runs in masters that are not fmpy: libcosimpy (Open Simulation Platform;
FMI 2.0 only, FMI 3 crashes it) and ecospy (FMI 2.0 and 3.0; needs Debian's libtbb12).

Each run is a subprocess: a crash inside a third-party master is a test failure, not a dead
pytest. The script steps the model for a few communication steps and reports the simulated
time and every Float64 output, which must be finite.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from fmpy import read_model_description

from fmu_harness import MODEL_FMI

N_STEPS = 20

LIBCOSIM_SCRIPT = textwrap.dedent('''
    import json, sys
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    fmu, step, n, vrs = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), json.loads(sys.argv[4])
    inputs = json.loads(sys.argv[5]) if len(sys.argv) > 5 else {}
    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_step_size(step_size=int(round(step * 1e9)))
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=fmu, instance_name="model"))
    for vr, value in inputs.items():
        execution.real_initial_value(index, int(vr), value)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    ok = execution.step(step_count=n)
    time = execution.status().current_time * 1e-9
    values = observer.last_real_values(index, vrs) if vrs else []
    print(json.dumps({"ok": bool(ok), "time": time, "values": list(values)}))
''')

ECOS_SCRIPT = textwrap.dedent('''
    import json, sys
    from ecospy import EcosSimulation, EcosSimulationStructure

    fmu, step, n, names = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), json.loads(sys.argv[4])
    inputs = json.loads(sys.argv[5]) if len(sys.argv) > 5 else {}
    structure = EcosSimulationStructure()
    structure.add_model("model", fmu)
    with EcosSimulation(structure=structure, step_size=step) as sim:
        sim.init()
        for name, value in inputs.items():
            sim.set_real(f"model::{name}", value)
        sim.step(n)
        time = sim.get_time()
        values = [sim.get_real(f"model::{name}") for name in names]
        sim.terminate()
    print(json.dumps({"ok": True, "time": time, "values": values}))
''')


def _outputs(fmu: Path) -> tuple[float, list[tuple[str, int]]]:
    md = read_model_description(str(fmu))
    step = md.defaultExperiment.stepSize if md.defaultExperiment and md.defaultExperiment.stepSize else 1e-3
    outputs = [(v.name, v.valueReference) for v in md.modelVariables
               if v.causality == "output" and v.type in ("Real", "Float64")]
    return float(step), outputs


def _run(script: str, *args: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"master exited with {proc.returncode}:\n{proc.stderr[-3000:]}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("model, fmi", [p for p in MODEL_FMI if p.values[1] == 2])
def test_libcosimpy_runs_the_fmu(model: str, fmi: int, built_fmu) -> None:
    pytest.importorskip("libcosimpy")
    fmu = built_fmu(model, fmi)
    step, outputs = _outputs(fmu)
    result = _run(LIBCOSIM_SCRIPT, str(fmu), repr(step), str(N_STEPS), json.dumps([vr for _, vr in outputs]))
    assert result["ok"]
    assert math.isclose(result["time"], N_STEPS * step, rel_tol=1e-9)
    assert len(result["values"]) == len(outputs)
    assert all(math.isfinite(x) for x in result["values"])


@pytest.mark.parametrize("model, fmi", MODEL_FMI)
def test_ecospy_runs_the_fmu(model: str, fmi: int, built_fmu, ecospy_module) -> None:
    fmu = built_fmu(model, fmi)
    step, outputs = _outputs(fmu)
    result = _run(ECOS_SCRIPT, str(fmu), repr(step), str(N_STEPS), json.dumps([name for name, _ in outputs]))
    assert math.isclose(result["time"], N_STEPS * step, rel_tol=1e-9)
    assert all(math.isfinite(x) for x in result["values"])


def test_passthrough_values_agree_across_masters(built_fmu, ecospy_module) -> None:
    """The same FMU gives the same output in fmpy, libcosimpy and ecospy (u = 0.625 -> y = u)."""
    from fmu_harness import Slave

    fmu = built_fmu("Passthrough", 2)
    slave = Slave(fmu)
    try:
        slave.initialize()
        slave.set("u", 0.625)
        for k in range(N_STEPS):
            slave.step(k * 1e-3, 1e-3)
        ours = slave.get("y")
    finally:
        slave.close()
    lib = _run(LIBCOSIM_SCRIPT, str(fmu), "0.001", str(N_STEPS), json.dumps([2]), json.dumps({"1": 0.625}))
    eco = _run(ECOS_SCRIPT, str(fmu), "0.001", str(N_STEPS), json.dumps(["y"]), json.dumps({"u": 0.625}))
    assert ours == lib["values"][0] == eco["values"][0] == 0.625
