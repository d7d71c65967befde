"""Solving an algebraic loop between FMUs at a communication point (``loops = "solve"``).

The loop's members (`cosim.graph.AlgebraicLoop`) are evaluated in their order -- set inputs from
the bus, read outputs into the bus -- with the values of the *torn* connections (those into an
instance evaluated before their source) taken from a guess u. One evaluation is a map u -> G(u)
(the torn sources' new outputs). The solver looks for u = G(u):

1. fixed-point iterations with Aitken's dynamic relaxation (Irons-Tuck form) for the first
   `FIXED_POINT_ITERATIONS` iterations, starting from the previous communication point's solution;
2. then Newton's method on F(u) = G(u) - u with a forward-difference Jacobian (one extra evaluation
   per iterated value), at most `MAX_ITERATIONS` iterations in all.

Converged when every iterated value satisfies |G(u) - u| <= tol * max(|u|, 1) (``loop_tolerance``,
relative for values above 1, absolute below). FMUs are only set and read, never stepped, during the
iteration. A loop that does not converge raises `LoopError` naming the loop, the time and the
residual.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import numpy as np

from cosim.errors import CosimError

logger = logging.getLogger(__name__)

FIXED_POINT_ITERATIONS = 10
MAX_ITERATIONS = 50
#: First relaxation factor of Aitken's method.
INITIAL_RELAXATION = 0.5


class LoopError(CosimError, RuntimeError):
    """An algebraic loop did not converge at a communication point.

    Attributes
    ----------
    loop : str
        The loop's description (members and one cycle).
    time : float
        The communication point [s].
    step : int
        Its index (set by the master).
    residual : float
        Largest scaled |G(u) - u| of the last iteration.
    result : object or None
        The partial `cosim.recording.RunResult` (set by the master).
    """

    def __init__(self, loop: str, time: float, residual: float, iterations: int, detail: str = "") -> None:
        self.loop = loop
        self.time = time
        self.step = -1
        self.residual = residual
        self.iterations = iterations
        self.detail = detail
        self.result = None
        self.saved_to: str | None = None
        super().__init__(self._text())

    def __reduce__(self) -> tuple:
        return (type(self), (self.loop, self.time, self.residual, self.iterations, self.detail), self.__dict__)

    def _text(self) -> str:
        text = (f"{self.loop} did not converge at t = {self.time:.6g} s after {self.iterations} iterations "
                f"(largest scaled change {self.residual:.3g}){self.detail}; check the loop has a solution, "
                "loosen loop_tolerance, or break the loop with a state")
        if self.saved_to:
            text += f" -- results up to this point saved in {self.saved_to}"
        return text

    def __str__(self) -> str:
        return self._text()


class LoopSolver:
    """Iterates one algebraic loop at each communication point (see the module docstring).

    Parameters
    ----------
    name : str
        Loop description for messages.
    calls : sequence of callable
        One evaluation: every member's setters then getters, in member order (``f(t)``).
    bus : numpy.ndarray
        The master's float64 signal bus.
    slots : sequence of int
        Bus slots of the torn connections' sources (one per iterated value).
    tolerance : float
        ``loop_tolerance``.
    """

    def __init__(self, name: str, calls: Sequence[Callable[[float], None]], bus: np.ndarray,
                 slots: Sequence[int], tolerance: float) -> None:
        self.name = name
        self.calls = list(calls)
        self.bus = bus
        self.slots = np.asarray(slots, dtype=np.intp)
        self.tolerance = float(tolerance)
        #: statistics over the run: evaluations, iterations, Newton iterations, worst count per point
        self.evaluations = 0
        self.iterations = 0
        self.newton_iterations = 0
        self.max_iterations_at_a_point = 0

    def reset(self) -> None:
        """Zero the statistics (before a rerun)."""
        self.evaluations = self.iterations = self.newton_iterations = self.max_iterations_at_a_point = 0

    def _evaluate(self, u: np.ndarray, t: float) -> np.ndarray:
        bus = self.bus
        bus[self.slots] = u
        for f in self.calls:
            f(t)
        self.evaluations += 1
        return bus[self.slots]

    def _scaled(self, r: np.ndarray, u: np.ndarray) -> float:
        return float(np.max(np.abs(r) / np.maximum(np.abs(u), 1.0))) if len(r) else 0.0

    def __call__(self, t: float) -> None:
        """Solve the loop at communication point ``t``; the bus holds the solution on return."""
        u = self.bus[self.slots].copy()
        g = self._evaluate(u, t)
        r = g - u
        residual = self._scaled(r, u)
        it = 0
        omega = INITIAL_RELAXATION
        r_prev: np.ndarray | None = None
        while not residual <= self.tolerance:
            if not np.all(np.isfinite(g)):
                raise LoopError(self.name, t, float("nan"), it, "; an FMU returned a non-finite value")
            if it >= MAX_ITERATIONS:
                raise LoopError(self.name, t, residual, it)
            it += 1
            if it <= FIXED_POINT_ITERATIONS:
                if r_prev is not None:
                    dr = r - r_prev
                    denom = float(dr @ dr)
                    if denom > 0.0:
                        omega = -omega * float(r_prev @ dr) / denom
                        omega = float(np.clip(omega, -2.0, 2.0)) or INITIAL_RELAXATION
                r_prev = r.copy()
                u = u + omega * r
            else:
                self.newton_iterations += 1
                u = u + self._newton_step(u, r, t)
                r_prev = None
            g = self._evaluate(u, t)
            r = g - u
            residual = self._scaled(r, u)
        self.iterations += it
        self.max_iterations_at_a_point = max(self.max_iterations_at_a_point, it)

    def _newton_step(self, u: np.ndarray, r: np.ndarray, t: float) -> np.ndarray:
        n = len(u)
        jac = np.empty((n, n))
        for j in range(n):
            du = 1.4901161193847656e-08 * max(abs(u[j]), 1.0)  # sqrt(machine epsilon)
            up = u.copy()
            up[j] += du
            jac[:, j] = ((self._evaluate(up, t) - up) - r) / du
        try:
            return np.linalg.solve(jac, -r)
        except np.linalg.LinAlgError:
            step, *_ = np.linalg.lstsq(jac, -r, rcond=None)
            return step


__all__ = ["LoopError", "LoopSolver", "FIXED_POINT_ITERATIONS", "MAX_ITERATIONS"]
