"""Rest-to-rest tip trajectories (paper 1 Sec. VI-G) and the Remark 1 guard."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.errors import ControllerError, TrajectoryError
from controller.laws.robots import Robot2Dof
from controller.trajectory import RestToRestTrajectory, rest_to_rest_profile

ROBOT = Robot2Dof()


def test_profile_is_rest_to_rest_and_smooth() -> None:
    assert rest_to_rest_profile(0.0) == (0.0, 0.0, 0.0)
    assert rest_to_rest_profile(1.0) == (1.0, 0.0, 0.0)
    for tau in (1e-6, 1 - 1e-6):
        s, ds, dds = rest_to_rest_profile(tau)
        assert abs(ds) < 1e-9 and abs(dds) < 1e-4
    # continuity of s, ds, dds at the junction of the two quartics
    lo, hi = rest_to_rest_profile(0.5 - 1e-9), rest_to_rest_profile(0.5 + 1e-9)
    assert np.allclose(lo, hi, atol=1e-7)
    assert rest_to_rest_profile(0.5)[0] == pytest.approx(0.5)


def test_profile_derivatives_are_consistent() -> None:
    tau = np.linspace(0.0, 1.0, 20001)
    vals = np.array([rest_to_rest_profile(float(x)) for x in tau])
    h = tau[1] - tau[0]
    assert np.allclose(np.gradient(vals[:, 0], h), vals[:, 1], atol=1e-3)
    assert np.allclose(np.gradient(vals[:, 1], h), vals[:, 2], atol=2e-3)
    assert np.all(np.diff(vals[:, 0]) >= 0.0)  # monotonic


def test_trajectory_moves_and_holds() -> None:
    traj = RestToRestTrajectory((0.0, 0.1), [((0.3, 0.4), 0.5, 1.5), ((-0.2, 0.0), 3.0, 2.0)])
    t = np.array([0.0, 0.4, 2.0, 2.5, 5.0, 9.0])
    ref = traj.evaluate(t)
    assert np.allclose(ref[0], [[0.0, 0.1], [0, 0], [0, 0]])
    assert np.allclose(ref[1], [[0.0, 0.1], [0, 0], [0, 0]])
    assert np.allclose(ref[2], [[0.3, 0.4], [0, 0], [0, 0]])
    assert np.allclose(ref[3], [[0.3, 0.4], [0, 0], [0, 0]])
    assert np.allclose(ref[4], [[-0.2, 0.0], [0, 0], [0, 0]])
    # mid-move: half way, peak velocity 2 * delta / T, zero acceleration
    mid = traj.evaluate(1.25)
    assert np.allclose(mid[0], [0.15, 0.25])
    assert np.allclose(mid[1], [2 * 0.3 / 1.5, 2 * 0.3 / 1.5])
    assert np.allclose(mid[2], [0.0, 0.0], atol=1e-12)
    assert traj.move_index(0.2) == -1 and traj.move_index(2.0) == 0 and traj.move_index(4.0) == 1


@pytest.mark.parametrize(
    "initial, moves, match",
    [
        ((0.0,), [((0.1, 0.2), 0.0, 1.0)], "axes"),
        ((0.0,), [((0.1,), 0.0, 0.0)], "duration"),
        ((0.0,), [((0.1,), 0.0, 1.0), ((0.2,), 0.5, 1.0)], "overlap"),
        ((0.0,), [((math.nan,), 0.0, 1.0)], "non-finite"),
    ],
)
def test_malformed_trajectories_are_refused(initial, moves, match) -> None:
    with pytest.raises(TrajectoryError, match=match):
        RestToRestTrajectory(initial, moves)


def test_remark1_refuses_attitude_near_vertical() -> None:
    # downwards: gravity bends the tip below the joint, so phi2* reaches the limit before theta2*
    traj = RestToRestTrajectory((0.0, 0.0), [((0.0, -1.49), 0.0, 3.0)])
    with pytest.raises(TrajectoryError, match=r"phi2\* = -1\.47.*Remark 1") as info:
        traj.check_vertical(ROBOT.Ka, ROBOT.Kg)
    assert isinstance(info.value, ControllerError)


def test_remark1_refuses_joint_reference_near_vertical() -> None:
    # phi2* = 1.40 stays below the 1.4708 limit and theta2* at rest is 1.415, but a fast azimuth move
    # at that attitude adds the centrifugal term sin(phi2) cos(phi2) dphi1^2 of P (2) to theta2* (15)
    fast = RestToRestTrajectory((0.0, 1.40), [((2.0, 1.40), 0.0, 0.35)])
    with pytest.raises(TrajectoryError, match=r"theta2\* = .*\(15\)"):
        fast.check_vertical(ROBOT.Ka, ROBOT.Kg)
    # the same move done slowly is accepted (Remark 1: slow the move down)
    slow = RestToRestTrajectory((0.0, 1.40), [((2.0, 1.40), 0.0, 5.0)])
    slow.check_vertical(ROBOT.Ka, ROBOT.Kg)
