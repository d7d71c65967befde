"""Rest-to-rest reference trajectories for the robot tip (paper 1 Sec. VI-G, paper 2 Sec. 3.2).

Paper 1 uses "curves formed of fourth-order polynomials designed to meet the needs of driving flexible
links". A single quartic cannot start and end at rest with zero acceleration (six conditions), so each
move is made of two quartic pieces joined at its midpoint::

    s(tau) = 8 tau^3 - 8 tau^4            0 <= tau <= 1/2
    s(tau) = 1 - s(1 - tau)               1/2 < tau <= 1

This profile has zero velocity and acceleration at both ends, is continuous up to the jerk at the
midpoint, and peaks at ``ds/dtau = 2`` (velocity) and ``|d2s/dtau2| = 6`` (acceleration).

A `RestToRestTrajectory` is a sequence of such moves between targets (one coordinate per axis), held
constant between moves. `RestToRestTrajectory.check_vertical` enforces paper 1 Remark 1: the
attitude ``phi2*`` and the joint reference ``theta2*`` of (15) must stay more than 0.1 rad away from
vertical.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controller.errors import TrajectoryError

__all__ = [
    "Move",
    "RestToRestTrajectory",
    "TrajectoryError",
    "VERTICAL_MARGIN",
    "rest_to_rest_profile",
]

VERTICAL_MARGIN: float = 0.1
"""Minimum distance [rad] of ``phi2*`` and ``theta2*`` from +-pi/2 (paper 1 Remark 1)."""


def rest_to_rest_profile(tau: float) -> tuple[float, float, float]:
    """Normalised rest-to-rest profile ``s(tau)`` and its first two derivatives w.r.t. ``tau``.

    Parameters
    ----------
    tau : float
        Normalised time in [0, 1] (clipped outside).

    Returns
    -------
    (s, ds, dds) : tuple of float
    """
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    if tau <= 0.5:
        t2 = tau * tau
        return 8.0 * t2 * tau - 8.0 * t2 * t2, 24.0 * t2 - 32.0 * t2 * tau, 48.0 * tau - 96.0 * t2
    r = 1.0 - tau
    r2 = r * r
    return 1.0 - (8.0 * r2 * r - 8.0 * r2 * r2), 24.0 * r2 - 32.0 * r2 * r, -(48.0 * r - 96.0 * r2)


@dataclass(frozen=True)
class Move:
    """One rest-to-rest move.

    Attributes
    ----------
    target : tuple of float
        Final position, one value per axis [rad].
    start : float
        Start time [s].
    duration : float
        Duration [s] (> 0).
    """

    target: tuple[float, ...]
    start: float
    duration: float


class RestToRestTrajectory:
    """A sequence of rest-to-rest moves of the tip reference (one or more axes).

    Parameters
    ----------
    initial : sequence of float
        Position before the first move, one value per axis [rad].
    moves : sequence of Move or (target, start, duration) tuples
        Moves in time order; a move must not start before the previous one ends.

    Raises
    ------
    TrajectoryError
        On a wrong number of axes, a non-positive duration, non-finite values or overlapping moves.
    """

    def __init__(
        self,
        initial: Sequence[float],
        moves: Sequence[Move | tuple[Sequence[float], float, float]] = (),
    ) -> None:
        self.initial: tuple[float, ...] = tuple(float(x) for x in initial)
        n = len(self.initial)
        if n == 0:
            raise TrajectoryError("a trajectory needs at least one axis (initial position is empty)")
        parsed: list[Move] = []
        for k, mv in enumerate(moves):
            if not isinstance(mv, Move):
                target, start, duration = mv
                mv = Move(tuple(float(x) for x in target), float(start), float(duration))
            if len(mv.target) != n:
                raise TrajectoryError(
                    f"move {k}: target has {len(mv.target)} axes, the initial position has {n}"
                )
            if not (mv.duration > 0.0 and math.isfinite(mv.duration)):
                raise TrajectoryError(f"move {k}: duration = {mv.duration!r} s, it must be > 0")
            values = (*mv.target, mv.start)
            if not all(math.isfinite(x) for x in values):
                raise TrajectoryError(f"move {k}: non-finite target or start time {values!r}")
            if parsed and mv.start < parsed[-1].start + parsed[-1].duration - 1e-12:
                prev = parsed[-1]
                raise TrajectoryError(
                    f"move {k} starts at {mv.start} s, before move {k - 1} ends at "
                    f"{prev.start + prev.duration} s: moves must not overlap"
                )
            parsed.append(mv)
        self.moves: tuple[Move, ...] = tuple(parsed)
        self.n_axes: int = n
        self._starts = [m.start for m in self.moves]
        self._ends = [m.start + m.duration for m in self.moves]
        self._origins = [self.initial] + [m.target for m in self.moves[:-1]]

    # -- queries -----------------------------------------------------------------------------------
    @property
    def end_time(self) -> float:
        """Time at which the last move ends (0 when there is none)."""
        return self._ends[-1] if self.moves else 0.0

    def targets(self) -> list[tuple[float, ...]]:
        """Rest positions: the initial one followed by each move's target (index = move index + 1)."""
        return [self.initial] + [m.target for m in self.moves]

    def move_index(self, t: float) -> int:
        """Index of the move that started last at ``t`` (-1 before the first move)."""
        return bisect.bisect_right(self._starts, t) - 1

    def sample(self, t: float, out: np.ndarray) -> int:
        """Reference at time ``t`` written into ``out`` (shape ``(3, n_axes)``: pos, vel, acc).

        Allocation-free; returns the index of the current move (-1 before the first one). The
        reference is the origin before a move starts and its target after it ends.
        """
        k = bisect.bisect_right(self._starts, t) - 1
        if k < 0:
            for i in range(self.n_axes):
                out[0, i] = self.initial[i]
                out[1, i] = 0.0
                out[2, i] = 0.0
            return k
        mv = self.moves[k]
        tau = (t - mv.start) / mv.duration
        s, ds, dds = rest_to_rest_profile(tau)
        inv_t = 1.0 / mv.duration
        origin = self._origins[k]
        target = mv.target
        for i in range(self.n_axes):
            delta = target[i] - origin[i]
            out[0, i] = origin[i] + delta * s
            out[1, i] = delta * ds * inv_t
            out[2, i] = delta * dds * inv_t * inv_t
        return k

    def evaluate(self, t: float | np.ndarray) -> np.ndarray:
        """Reference at one or many times (allocates; for analysis and tests).

        Returns
        -------
        numpy.ndarray
            Shape ``(3, n_axes)`` for a scalar ``t``, ``(len(t), 3, n_axes)`` for an array.
        """
        if np.ndim(t) == 0:
            out = np.empty((3, self.n_axes))
            self.sample(float(t), out)
            return out
        times = np.asarray(t, dtype=float)
        res = np.empty((times.size, 3, self.n_axes))
        for j, tj in enumerate(times):
            self.sample(float(tj), res[j])
        return res

    # -- paper 1 Remark 1 --------------------------------------------------------------------------
    def check_vertical(self, Ka: float, Kg: float, step: float = 1e-3) -> None:
        """Refuse a 2-axis tip trajectory that comes within 0.1 rad of vertical (paper 1 Remark 1).

        Checks ``|phi2*(t)| < pi/2 - 0.1`` and, with ``theta2*`` from (15),
        ``|theta2*(t)| < pi/2 - 0.1`` on a grid of spacing ``step`` over the whole trajectory
        (move ends included).

        Raises
        ------
        TrajectoryError
            Naming the offending value, its time and the limit.
        """
        from controller.laws.kinematics import KinematicsError, theta_star

        if self.n_axes != 2:
            raise TrajectoryError(
                f"check_vertical needs a 2-axis (azimuth, attitude) trajectory, this one has {self.n_axes}"
            )
        limit = math.pi / 2 - VERTICAL_MARGIN
        times = [0.0]
        for mv in self.moves:
            n = max(2, int(math.ceil(mv.duration / step)) + 1)
            times.extend(mv.start + mv.duration * j / (n - 1) for j in range(n))
        ref = np.empty((3, 2))
        for t in times:
            self.sample(t, ref)
            phi2 = float(ref[0, 1])
            if abs(phi2) >= limit:
                raise TrajectoryError(
                    f"tip attitude phi2* = {phi2:.4f} rad at t = {t:.4f} s is within {VERTICAL_MARGIN} rad "
                    f"of vertical (|phi2*| must stay < pi/2 - {VERTICAL_MARGIN} = {limit:.4f} rad, paper 1 "
                    "Remark 1): choose a lower target attitude or an intermediate waypoint"
                )
            try:
                _, th2 = theta_star(Ka, Kg, *(float(x) for x in ref.ravel()))
            except KinematicsError as exc:
                raise TrajectoryError(
                    f"joint reference theta* (15) does not exist at t = {t:.4f} s ({exc}); slow the move down"
                ) from exc
            if abs(th2) >= limit:
                raise TrajectoryError(
                    f"joint attitude reference theta2* = {th2:.4f} rad (15) at t = {t:.4f} s is within "
                    f"{VERTICAL_MARGIN} rad of vertical (|theta2*| must stay < {limit:.4f} rad, paper 1 "
                    "Remark 1): slow the move down (smaller accelerations) or lower the target attitude"
                )
