"""Third-party FMUs inside the robot system: OpenModelica FMUs (gemseo-fmu) and a pythonfmu filter."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.builtin import builtin_system
from cosim.errors import SystemDefinitionError
from cosim.master import Master
from cosim.port import PDPort

pytestmark = pytest.mark.usefixtures("both_engines")  # every test on the kernel and the Python path

pytest.importorskip("fmus")


def _port(system):
    return PDPort(["theta1", "theta2"], ["q1", "q2"], list(system.measured), kp=[20.0, 20.0], kd=[1.0, 1.0],
                  theta_ref=[0.3, 0.39], sample_time=0.002)


def test_swap_strain_gauge_for_openmodelica_sensor(gemseo_dir):
    """sg1 (ours) -> OpenModelica 'add' block (y = k1 u1 + k2 u2) as an ideal torque sensor."""
    ours = builtin_system("flexlink2dof")
    swapped = builtin_system("flexlink2dof").replace_fmu(
        "sg1", gemseo_dir / "add.fmu",
        variables={"Gamma_true": "u1", "Gamma_meas": "y", "theta2": None, "d_tip": None},
        start={"add.k1": 1.0, "add.k2": 1.0},
    )
    assert "sg1.u1" in [c.target for c in swapped.connections]
    assert swapped.measured["Gamma1"] == "sg1.y"
    runs = []
    for s in (ours, swapped):
        with Master(s) as m:
            runs.append(m.run(_port(s), duration=1.5))
    a, b = runs
    # an undisturbed gauge reads Gamma_true: the robot moves the same with either sensor
    np.testing.assert_allclose(b["plant.phi1"], a["plant.phi1"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(b["sg1.y"], a["sg1.Gamma_meas"], rtol=0, atol=1e-12)
    assert np.ptp(a["plant.phi1"]) > 0.1


def test_swap_needs_a_mapping_for_used_variables(gemseo_dir):
    with pytest.raises(SystemDefinitionError, match="uses variable 'theta2'; map it"):
        builtin_system("flexlink2dof").replace_fmu("sg1", gemseo_dir / "add.fmu",
                                                   variables={"Gamma_true": "u1", "Gamma_meas": "y"})
    with pytest.raises(SystemDefinitionError, match="measured signal 'Gamma1'.*cannot be dropped"):
        builtin_system("flexlink2dof").replace_fmu("sg1", gemseo_dir / "add.fmu",
                                                   variables={"Gamma_true": "u1", "Gamma_meas": None,
                                                              "theta2": None, "d_tip": None})


def _with_third_party_chain(gemseo_dir, lowpass_fmu, drift: float):
    s = builtin_system("flexlink2dof")
    s.add_fmu("drift", gemseo_dir / "ramp.fmu", start={"ramp.height": drift, "ramp.duration": 1.0, "ramp.startTime": 0.5})
    s.add_fmu("mix", gemseo_dir / "add.fmu")
    s.add_fmu("lp", lowpass_fmu, start={"T": 0.01})
    s.connect("sg1.Gamma_meas", "mix.u1").connect("drift.out", "mix.u2").connect("mix.y", "lp.u")
    s.measured["Gamma1"] = "lp.y"
    s.record("lp.y", "mix.y", "drift.out")
    s.settings.stop_time = 3.0
    return s


def test_third_party_filter_and_disturbance_in_the_loop(gemseo_dir, lowpass_fmu):
    """A pythonfmu low-pass filters sg1 before the controller; an OpenModelica ramp + add inject a
    torque-sensor drift: third-party components added to our system, inside the closed loop."""
    from cosim.scenario import make_port

    results = []
    for drift in (0.0, 0.02):
        s = _with_third_party_chain(gemseo_dir, lowpass_fmu, drift)
        port, name = make_port(s)          # the FOC (uses Gamma1) when the controller layer exists
        with Master(s) as m:
            assert m.graph.gauss_seidel_order.index("plant") < m.graph.gauss_seidel_order.index("lp")
            results.append(m.run(port))
    clean, drifted = results
    r = drifted
    assert r["drift.out"][-1] == pytest.approx(0.02)
    np.testing.assert_allclose(r["mix.y"], r["sg1.Gamma_meas"] + r["drift.out"], atol=1e-12)
    assert np.max(np.abs(r["lp.y"] - r["mix.y"])) > 1e-4          # the filter lags its input
    assert np.all(np.isfinite(r.data)) and np.all(np.isfinite(clean.data))
    # the controller acts on the drifted, filtered gauge: its commands change ...
    assert np.max(np.abs(drifted["port.q1"] - clean["port.q1"])) > 1e-3
    if name.endswith("foc"):
        # ... and the FOC rejects the offset (paper 1 condition (39)): the tip still reaches 0.3 rad
        assert abs(drifted["plant.phi1"][-1] - 0.3) < 5e-3
