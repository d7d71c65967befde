"""Closed loop on the FMU plant: the 1-DOF tip/force laws of paper 2 (Sec. 3.2-3.5, 4.5).

Built-in system ``flexlink1dof`` (plant with Coulomb friction 0.12 N m, amplifier saturating at
1.2 V, strain gauge, encoder) run by the cosim master; the law sees ``theta_m`` and ``Gamma_c`` only.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

cosim_builtin = pytest.importorskip("cosim.builtin")
from cosim.master import Master  # noqa: E402
from cosim.port import LawPort  # noqa: E402

from controller.registry import make_law  # noqa: E402
from controller.trajectory import RestToRestTrajectory  # noqa: E402

#: paper 2 Table 3 (the foam): rows "Gamma_c K v" -- the plant interpolates K, v between them
TABLE3 = "0.067 6.60 0.16; 0.076 7.34 0.17; 0.101 8.48 0.18; 0.145 9.44 0.19; 0.161 9.67 0.19; 0.183 9.91 0.20"
TORQUE_REF = 0.1  # paper 2 experiment 2


class SignalRecordingPort(LawPort):
    """The in-process port, also recording the law's internal signals (``read_signals``) every step."""

    def __init__(self, law, n_steps: int) -> None:
        super().__init__(law)
        self.signals = np.zeros((n_steps + 1, len(law.signal_names)))
        self._k = 0
        self.exchange = self._exchange

    def reset(self) -> None:
        super().reset()
        self._k = 0

    def _exchange(self, t: float, measured: np.ndarray, out: np.ndarray) -> None:
        self.law.step(t, measured, out)
        self.law.read_signals(self.signals[self._k])
        self._k += 1


def run(name: str, duration: float, starts: dict, trajectory: RestToRestTrajectory | None = None, **kw):
    system = cosim_builtin.builtin_system("flexlink1dof")
    system.settings.stop_time = duration
    for ref, value in starts.items():
        system.set_start(ref, value)
    law = make_law(name, trajectory=trajectory, torque_ref=TORQUE_REF, **kw)
    port = SignalRecordingPort(law, int(round(duration / law.sample_time)))
    with Master(system) as master:
        res = master.run(port, duration=duration)
    assert res.complete
    res.law_signals = port.signals[: port._k]
    return res, law


def test_free_motion_tracks_the_prefiltered_reference() -> None:
    res, law = run("dalpha", 4.0, {"plant.env_enabled": False})
    t = res.time
    ref = law.trajectory.evaluate(t)[:, 0, 0]
    eps = 1.0 / 60.0
    # Lemma 1: theta_l = M(s) theta_l^d with M = 1/(1 + eps s)^2 (continuous, independent of the law)
    _, m_ref, _ = signal.lsim(([1.0], [eps * eps, 2 * eps, 1.0]), ref, t)
    err = res["plant.theta_l"] - m_ref
    assert np.max(np.abs(err)) < 0.01 * 0.8  # within 1 % of the 0.8 rad move, Coulomb friction on
    late = t > 3.0
    assert np.max(np.abs(res["plant.theta_l"][late] - 0.8)) < 2e-3
    assert law.stage == 1  # no contact in free space: the detector stayed quiet


@pytest.fixture(scope="module")
def foam_runs() -> dict[str, tuple]:
    starts = {"plant.impedance_table": TABLE3}
    return {name: run(name, 5.0, starts) for name in ("dalpha", "pd")}


def test_contact_is_detected_when_the_tip_touches(foam_runs) -> None:
    res, law = foam_runs["dalpha"]
    touch = res.time[np.argmax(res["plant.in_contact"] > 0.5)]
    assert touch < law.t_contact < touch + 0.1
    assert law.t_contact < law.t_reached < law.t_steady  # stages 2 -> 3 -> 4 in order
    stage = res.law_signals[:, list(law.signal_names).index("stage")]
    assert np.all(np.diff(stage) >= 0) and set(np.unique(stage)) == {1.0, 2.0, 3.0, 4.0}
    assert law.stage == 4


@pytest.mark.parametrize("name", ["dalpha", "pd"])
def test_commanded_torque_is_reached_against_the_table3_foam(foam_runs, name: str) -> None:
    res, law = foam_runs[name]
    late = res.time > 4.0
    gamma = np.mean(res["plant.Gamma_c"][late])
    assert abs(gamma - TORQUE_REF) < 0.02 * TORQUE_REF, f"{name}: Gamma_c = {gamma:.5f} N m"
    assert law.settled


def test_commanded_torque_is_reached_with_gauge_noise() -> None:
    starts = {"plant.impedance_table": TABLE3, "sg.noise_type": 1, "sg.noise_sigma": 5e-4, "sg.seed": 7}
    res, law = run("dalpha", 6.0, starts)
    gamma = np.mean(res["plant.Gamma_c"][res.time > 5.0])
    assert abs(gamma - TORQUE_REF) < 0.02 * TORQUE_REF, f"Gamma_c = {gamma:.5f} N m"


def test_rebounds_do_not_destabilise_the_loop() -> None:
    # a fast move onto a lightly damped object: the tip bounces off (several contact intervals) and
    # the same controller settles on the commanded torque (Theorems 1-2: quadratic stability)
    starts = {"plant.K_env": 8.48, "plant.v_env": 0.05}
    fast = RestToRestTrajectory((0.0,), [((0.8,), 0.2, 0.4)])
    res, law = run("dalpha", 5.0, starts, trajectory=fast)
    assert res["plant.contact_count"][-1] >= 2
    late = res.time > 4.0
    assert abs(np.mean(res["plant.Gamma_c"][late]) - TORQUE_REF) < 0.02 * TORQUE_REF
    assert np.ptp(res["plant.theta_m"][late]) < 1e-3  # at rest, no limit cycle
    assert np.max(np.abs(res["plant.theta_l"])) < 1.0
