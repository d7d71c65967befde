"""The container FMU validates (fmpy, the FMU Compliance Checker's ModelStructure rules), declares
the dependencies its runtime has, and our master closes the FOC loop around it."""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from cosim.builtin import builtin_system
from cosim.container import DelayedCommandPort, export_container
from cosim.master import Master
from cosim.port import LawPort
from cosim.system import System

pytest.importorskip("fmus")

OUT = {"phi1": "plant.phi1", "phi2": "plant.phi2", "tau1": "amp1.tau"}


def _structure(path) -> tuple[ET.Element, list[ET.Element]]:
    root = ET.fromstring(zipfile.ZipFile(path).read("modelDescription.xml"))
    if root.get("fmiVersion") == "2.0":
        variables = list(root.find("ModelVariables"))
    else:
        variables = [v for v in root.find("ModelVariables")]
    return root, variables


def compliance_problems(path) -> list[str]:
    """The ModelStructure rules of the FMI standard the FMU Compliance Checker (FMI Library) applies:
    Outputs lists exactly the outputs, in ascending order; an output's dependencies are inputs,
    ascending; InitialUnknowns lists the outputs with initial="calculated"/"approx", ascending, whose
    dependencies are inputs or initial="exact" variables."""
    root, variables = _structure(path)
    fmi2 = root.get("fmiVersion") == "2.0"
    problems = []
    if fmi2:
        index = {i + 1: v for i, v in enumerate(variables)}
        outputs = [int(u.get("index")) for u in root.findall("ModelStructure/Outputs/Unknown")]
        initial = root.findall("ModelStructure/InitialUnknowns/Unknown")
        out_deps = {int(u.get("index")): u.get("dependencies") for u in root.findall("ModelStructure/Outputs/Unknown")}
        key = "index"
    else:
        index = {int(v.get("valueReference")): v for v in variables}
        outputs = [int(u.get("valueReference")) for u in root.findall("ModelStructure/Output")]
        initial = root.findall("ModelStructure/InitialUnknown")
        out_deps = {int(u.get("valueReference")): u.get("dependencies") for u in root.findall("ModelStructure/Output")}
        key = "valueReference"
    expected = sorted(k for k, v in index.items() if v.get("causality") == "output")
    if outputs != expected:
        problems.append(f"Outputs {outputs} != outputs {expected}")
    for k, deps in out_deps.items():
        if deps is None:
            problems.append(f"output {k} has no dependencies attribute")
            continue
        d = [int(x) for x in deps.split()]
        if d != sorted(d) or any(index[x].get("causality") != "input" for x in d):
            problems.append(f"output {k}: dependencies {d} must be inputs, ascending")
    init = [int(u.get(key)) for u in initial]
    wanted = sorted(k for k, v in index.items() if v.get("causality") == "output"
                    and v.get("initial") in ("calculated", "approx"))
    if init != wanted:
        problems.append(f"InitialUnknowns {init} != {wanted}")
    for u in initial:
        d = [int(x) for x in (u.get("dependencies") or "").split()]
        if d != sorted(d) or any(index[x].get("causality") != "input" and index[x].get("initial") != "exact"
                                 for x in d):
            problems.append(f"initial unknown {u.get(key)}: dependencies {d} must be inputs or exact, ascending")
    return problems


@pytest.fixture(scope="module")
def containers(tmp_path_factory):
    folder = tmp_path_factory.mktemp("containers")
    out = {}
    for inner, outer in ((2, 2), (3, 3), (3, 2)):
        s = builtin_system("flexlink2dof", fmi=inner)
        out[(inner, outer)] = (export_container(s, folder / f"robot-{inner}-{outer}.fmu", outputs=OUT, fmi=outer), s)
    return out


@pytest.mark.parametrize("inner, outer", [(2, 2), (3, 3), (3, 2)])
def test_fmpy_validate_and_compliance_rules_report_nothing(containers, inner, outer):
    from fmpy.validation import validate_fmu

    path, _ = containers[(inner, outer)]
    assert validate_fmu(str(path)) == []
    assert compliance_problems(path) == []


def test_dependencies_follow_the_runtime(tmp_path):
    """An output depends on a container input only through the same inner FMU: the internal
    connections are copied inside doStep (and when initialization ends), which the runtime shows."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    s = (System("chain", 0.002, 1.0).add_fmu("amp", "MotorAmplifier", start={"n": 100.0, "K_m": 0.003})
         .add_fmu("sg", "StrainGauge", start={"channel": 2}).connect("amp.tau", "sg.Gamma_true")
         .command("q", "amp.u"))
    path = export_container(s, tmp_path / "chain.fmu", outputs={"tau": "amp.tau", "G": "sg.Gamma_meas"})
    md = read_model_description(str(path))
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    init = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.initialUnknowns}
    assert deps == {"tau": ["q"], "G": []}
    assert init["tau"] == ["amp.K_m", "amp.n", "q"] and init["G"] == ["amp.K_m", "amp.n", "q", "sg.channel"]
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier="container_fmu",
                    instanceName="c")
    try:
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([vr["q"]], [1.0])
        fmu.exitInitializationMode()
        assert fmu.getReal([vr["tau"], vr["G"]]) == [0.3, 0.3]          # connections copied at the end of init
        fmu.setReal([vr["q"]], [0.5])
        assert fmu.getReal([vr["tau"], vr["G"]]) == [0.15, 0.3]         # direct: same FMU only
        fmu.doStep(0.0, 0.002)
        assert fmu.getReal([vr["tau"], vr["G"]]) == [0.15, 0.15]        # the connection moves in doStep
        fmu.terminate()
    finally:
        fmu.freeInstance()


@pytest.mark.parametrize("inner, outer", [(2, 2), (3, 3)])
def test_master_closes_the_foc_loop_around_the_container(containers, inner, outer):
    """FOC around the container == FOC on the uncontained system with commands one step late."""
    from controller.registry import make_law

    path, s = containers[(inner, outer)]
    n, h = 1000, s.settings.step_size
    c = System("contained", h, n * h).add_fmu("robot", path)
    for sig in s.measured:
        c.measure(sig, f"robot.{sig}")
    for sig in s.commands:
        c.command(sig, f"robot.{sig}")
    c.record(*[f"robot.{x}" for x in [*OUT, *s.measured]])
    with Master(c) as master:
        contained = master.run(LawPort(make_law("foc", robot="2dof")), duration=n * h)
    u = s.copy()
    u.record(*OUT.values())
    with Master(u) as master:
        reference = master.run(DelayedCommandPort(LawPort(make_law("foc", robot="2dof"))), duration=n * h)
    for name in [*OUT, *s.measured]:
        if name == "tau1":
            continue
        np.testing.assert_allclose(contained[f"robot.{name}"], reference[OUT.get(name) or s.measured[name]],
                                   rtol=0, atol=1e-12, err_msg=name)
    # the amplifier the command goes into shows it at once (a direct dependency of the container)
    np.testing.assert_allclose(contained["robot.tau1"][:-1], reference["amp1.tau"][1:], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(contained["port.q1"][:-1], reference["port.q1"][1:])
    assert np.ptp(contained["robot.phi1"]) > 0.1                     # the FOC moves the tip


def test_commands_one_step_late_is_the_documented_shift(containers):
    """Open loop from rest the one-step command delay is a one-step shift of every output."""
    from cosim.port import OpenLoopPort

    path, s = containers[(2, 2)]
    n, h = 300, s.settings.step_size

    def q(t: float) -> list[float]:
        return [0.8 * np.sin(3.0 * t), 0.3 * np.sin(2.0 * t)]

    c = System("contained", h, n * h).add_fmu("robot", path).record("robot.phi1", "robot.theta2")
    for sig in s.commands:
        c.command(sig, f"robot.{sig}")
    with Master(c) as master:
        contained = master.run(OpenLoopPort(["q1", "q2"], q), duration=n * h)
    u = s.copy().record("plant.phi1")
    with Master(u) as master:
        ours = master.run(OpenLoopPort(["q1", "q2"], q, list(u.measured)), duration=n * h)
    np.testing.assert_allclose(contained["robot.phi1"][1:], ours["plant.phi1"][:-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(contained["robot.theta2"][1:], ours["enc2.theta_meas"][:-1], rtol=0, atol=1e-12)
