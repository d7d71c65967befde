"""FMI forbids freeing an instance twice; our FMUs must not crash the host when a master does it.

Each case runs in a subprocess: before the fix a double free crashed the process (SIGSEGV/SIGABRT).
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent('''
    import sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave
    path, fmi = sys.argv[1], int(sys.argv[2])
    md = read_model_description(path)
    unzip = extract(path)
    cls = FMU2Slave if fmi == 2 else FMU3Slave
    slaves = []
    for name in ("a", "b"):
        s = cls(guid=md.guid if fmi == 2 else md.instantiationToken, unzipDirectory=unzip,
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        s.instantiate()
        slaves.append(s)
    a, b = slaves
    comp = a.component
    free = b._functions["fmi%dFreeInstance" % fmi]   # the raw function (fmpy's freeInstance also unloads)
    free(comp)
    free(comp)                # the second free of the same pointer: ignored
    b.setupExperiment(startTime=0.0) if fmi == 2 else None
    b.enterInitializationMode() if fmi == 2 else b.enterInitializationMode(startTime=0.0)
    b.exitInitializationMode()
    b.doStep(0.0, 0.001)      # the other instance is untouched
    b.terminate()
    b.freeInstance()
    print("survived")
''')


@pytest.mark.parametrize("model", ["Passthrough", "MotorAmplifier"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_double_free_is_harmless(model, fmi, built_fmu):
    fmu = built_fmu(model, fmi)
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(fmu), str(fmi)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().endswith("survived")
