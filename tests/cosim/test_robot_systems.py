"""The built-in robot systems on our FMUs: FMI 2/3, Jacobi vs Gauss-Seidel, errors mid-run."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.builtin import available_systems, builtin_system
from cosim.errors import StepError, SystemDefinitionError
from cosim.master import Master
from cosim.port import OpenLoopPort, PDPort
from cosim.recording import load_run

pytestmark = pytest.mark.usefixtures("both_engines")  # every test on the kernel and the Python path

pytest.importorskip("fmus")


def _q(t: float) -> list[float]:
    return [0.8 * np.sin(3.0 * t), 0.5 * np.sin(2.0 * t) + 0.3]


def _open_loop(system):
    return OpenLoopPort(["q1", "q2"], _q, list(system.measured))


def test_builtin_systems_check():
    assert available_systems() == ["flexlink1dof", "flexlink2dof"]
    for name in available_systems():
        for fmi in (2, 3):
            checked = builtin_system(name, fmi=fmi).check()
            assert all(f.fmi_version == fmi for f in checked.files.values())
    s2 = builtin_system("flexlink2dof")
    assert list(s2.measured) == ["theta1", "theta2", "Gamma1", "Gamma2"] and list(s2.commands) == ["q1", "q2"]
    assert s2.settings.step_size == 0.002 and builtin_system("flexlink1dof").settings.step_size == 0.001


def test_fmi2_and_fmi3_give_the_same_run():
    results = []
    for fmi in (2, 3):
        s = builtin_system("flexlink2dof", fmi=fmi)
        with Master(s) as m:
            results.append(m.run(_open_loop(s), duration=1.0))
    assert np.array_equal(results[0].data, results[1].data)


def test_skipping_redundant_calls_changes_nothing():
    s = builtin_system("flexlink2dof")
    s.set_start("amp1.current_lag", 0.005).set_start("sg1.lowpass_cutoff", 30.0)
    port = PDPort(["theta1", "theta2"], ["q1", "q2"], list(s.measured), kp=[5.0, 5.0], kd=[0.5, 0.5],
                  theta_ref=[0.3, 0.3], sample_time=0.002)
    for alg in ("gauss-seidel", "jacobi"):
        with Master(s, algorithm=alg) as m:
            a = m.run(port, duration=1.0)
            b = m.run(port, duration=1.0, skip_redundant=False)
        assert np.array_equal(a.data, b.data)
        assert abs(a["plant.theta1"][-1]) > 0.05  # the robot moved


def _run(alg: str, h: float):
    s = builtin_system("flexlink2dof")
    s.settings.stop_time = 1.0
    for amp in ("amp1", "amp2"):        # a state behind a direct-feedthrough output: GS != Jacobi
        s.set_start(f"{amp}.current_lag", 0.01)
    s.set_start("sg1.lowpass_cutoff", 20.0)
    for enc in ("enc1", "enc2"):        # ideal encoders: no quantisation in the comparison
        s.set_start(f"{enc}.counts_per_rev", 0)
    with Master(s, algorithm=alg, step_size=h) as m:
        return m.run(_open_loop(s))


COLS = ["plant.theta1", "plant.theta2", "plant.phi1", "sg1.Gamma_meas"]


@pytest.mark.slow
def test_jacobi_vs_gauss_seidel_order_ts_and_convergence():
    hs = [0.002, 0.001, 0.0005]
    runs = {alg: [_run(alg, h) for h in hs] for alg in ("jacobi", "gauss-seidel")}
    # Jacobi - Gauss-Seidel = O(Ts): halves with Ts
    gap = [max(np.max(np.abs(j[c] - g[c])) for c in COLS) for j, g in zip(runs["jacobi"], runs["gauss-seidel"])]
    assert gap[0] > 1e-4                      # they do differ ...
    assert gap[0] < 10 * hs[0]                # ... by O(Ts) (here ~2 Ts)
    for a, b in zip(gap, gap[1:]):
        assert 0.4 < b / a < 0.6
    # each converges as Ts halves (self-convergence on the common grid)
    for alg, rs in runs.items():
        d = [max(np.max(np.abs(x[c] - y[c][::2])) for c in COLS) for x, y in zip(rs, rs[1:])]
        assert d[1] < 0.6 * d[0], (alg, d)


def test_unit_mismatch_rad_into_torque_on_our_fmus():
    s = builtin_system("flexlink2dof")
    s.connections = [c for c in s.connections if c.target != "sg1.Gamma_true"]
    s.connect("enc1.theta_meas", "sg1.Gamma_true")
    with pytest.raises(SystemDefinitionError, match="unit mismatch, output 'enc1.theta_meas' is in rad but input 'sg1.Gamma_true' expects N.m"):
        s.check()


def test_plant_reaching_vertical_stops_the_run_and_saves(tmp_path):
    s = builtin_system("flexlink2dof")
    with Master(s) as m:
        with pytest.raises(StepError) as info:
            m.run(OpenLoopPort(["q1", "q2"], lambda t: [0.0, 3.0], list(s.measured)), out_dir=tmp_path / "v")
    err = info.value
    assert err.instance == "plant" and err.function == "fmi2DoStep" and err.status == 3
    assert "vertical configuration" in str(err) and err.step > 10
    assert err.time == pytest.approx(err.step * 0.002)
    back = load_run(tmp_path / "v")
    assert not back.complete and len(back.time) == err.step + 1
    assert back["plant.theta2"][-1] > 1.0 and np.all(np.isfinite(back.data))
    assert "vertical configuration" in " ".join(back.metadata["failure"]["fmu_log"])


def test_1dof_system_runs_with_contact():
    s = builtin_system("flexlink1dof")
    with Master(s) as m:
        r = m.run(OpenLoopPort(["q"], lambda t: [0.8], list(s.measured)), duration=2.0)  # 0.24 N.m > Coulomb 0.12
    assert r["plant.contact_count"][-1] >= 1 and r["plant.F_contact"].max() > 0.0


@pytest.mark.parametrize("fmi", [2, 3])
def test_int32_and_boolean_signals_recorded(fmi):
    s = builtin_system("flexlink2dof", fmi=fmi).record("enc1.counts", "plant.stuck1", "plant.stuck2")
    with Master(s) as m:
        r = m.run(OpenLoopPort(["q1", "q2"], lambda t: [0.6, 0.0], list(s.measured)), duration=0.5)
    counts = r["enc1.counts"]
    # counts = floor(theta / (2 pi / (2000 * 100))) on the encoder's own reading
    np.testing.assert_array_equal(counts, np.floor(r["enc1.theta_meas"] / (2 * np.pi / 200000) + 1e-6))
    assert counts[-1] > 100 and set(np.unique(r["plant.stuck2"])) <= {0.0, 1.0}
    assert r["plant.stuck1"][0] == 1.0 and r["plant.stuck1"][-1] == 0.0   # motor 1 breaks away
