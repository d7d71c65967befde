"""The whole robot as one container FMU: fmpy and libcosimpy (independent master) vs our master."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.builtin import builtin_system
from cosim.master import Master
from cosim.port import OpenLoopPort

pytest.importorskip("fmus")

H = 0.002
N = 600
OUT = {"phi1": "plant.phi1", "phi2": "plant.phi2", "theta1_true": "plant.theta1", "Gamma_coup1": "plant.Gamma_coup1"}


def _q(t: float) -> list[float]:
    return [0.8 * np.sin(3.0 * t), 0.3 * np.sin(2.0 * t)]


@pytest.fixture(scope="module")
def robot_container(tmp_path_factory):
    from cosim.container import export_container

    s = builtin_system("flexlink2dof", fmi=2)
    s.settings.algorithm = "jacobi"
    s.settings.stop_time = N * H
    s.set_start("sg1.offset", 0.002).set_start("sg1.disturbance_unit", 1)   # a start value that matters
    path = export_container(s, tmp_path_factory.mktemp("container") / "robot.fmu", outputs=OUT)
    s.record(*OUT.values())
    with Master(s) as m:
        ours = m.run(OpenLoopPort(["q1", "q2"], _q, list(s.measured)))
    return path, s, ours


def _ours(ours, s, name):
    ref = OUT.get(name) or s.measured[name]
    return ours[ref]


def test_container_in_fmpy_matches_master(robot_container):
    import fmpy

    path, s, ours = robot_container
    t = np.arange(N + 1) * H
    signals = np.array([(ti, *_q(ti)) for ti in t], dtype=[("time", "f8"), ("q1", "f8"), ("q2", "f8")])
    names = list(OUT) + list(s.measured)
    res = fmpy.simulate_fmu(str(path), step_size=H, output_interval=H, stop_time=N * H, input=signals, output=names)
    assert len(res) == N + 1
    for name in names:
        # the container reports at t_{k+1} the values sampled at t_k (see cosim.container)
        np.testing.assert_allclose(res[name][1:], _ours(ours, s, name)[:-1], rtol=0, atol=1e-9, err_msg=name)
    assert np.ptp(res["phi1"]) > 0.05 and abs(res["Gamma1"]).max() > 1e-3


def test_container_in_libcosimpy_matches_master(robot_container):
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    path, s, ours = robot_container
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(step_size=int(round(H * 1e9)))
    idx = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(path), instance_name="robot"))
    vrs = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    manipulator = CosimManipulator.create_override()
    observer = CosimObserver.create_last_value()
    ex.add_manipulator(manipulator=manipulator)
    ex.add_observer(observer=observer)
    names = list(OUT) + list(s.measured)
    got = []
    for k in range(N):
        manipulator.slave_real_values(idx, [vrs["q1"], vrs["q2"]], _q(k * H))
        assert ex.step()
        got.append(observer.last_real_values(idx, [vrs[n] for n in names]))
    got = np.array(got)            # row k: values at t_{k+1}
    for j, name in enumerate(names):
        np.testing.assert_allclose(got[:, j], _ours(ours, s, name)[:-1], rtol=0, atol=1e-9, err_msg=name)


@pytest.mark.parametrize("options,match", [
    ({"interface": "model-exchange"}, "instance 'm' runs model exchange: fmpy's container steps co-simulation"),
    ({"step_size": 0.005}, "instance 'm' has its own step_size"),
])
def test_container_refuses_what_fmpy_cannot_hold(tmp_path, gemseo_dir, options, match):
    from cosim.container import export_container
    from cosim.errors import SystemDefinitionError
    from cosim.system import System

    s = System("c", 0.01, 1.0).add_fmu("m", gemseo_dir / "Mass_Damper.fmu", **options)
    with pytest.raises(SystemDefinitionError, match=match):
        export_container(s, tmp_path / "c.fmu", outputs={"y": "m.y"})
