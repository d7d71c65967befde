"""Quadratic stability of paper 2's switching free/contact system (Sec. 3.3.1, Theorems 1-2, (34)-(40)).

The closed loops (35) ``H_i = C M G_p(K_i, v_i) / (1 + C M G_p(K_i, v_i))`` switch at unknown instants
between free motion (``K = v = 0``) and contacts with environments ``(K_i, v_i)``. The cited result
([29]) gives quadratic stability if (1) every ``H_i`` is stable and (2) the phases of the closed-loop
denominators differ by less than pi/2 at every frequency (34). In the normalised variables of
Theorem 1 (``w_n = w / w0``, ``K' = K / (m w0^2)``, ``v' = v / (m w0)``, ``X = 1 + C(jw) M(jw)``)
the denominator is ``D_{K,v}(w_n) = (X_r - w_n^2 + K') + j (X_i + (v0' + v') w_n)`` and

* Theorem 1 (pair l, k): ``Re(D_k conj(D_l)) > 0`` for all ``w_n`` (37);
* Theorem 2 (box ``[K_lo, K_hi] x [v_lo, v_hi]``): for every centre ``(K'_m, v'_m)`` in the box,
  ``|D_{K_m, v_m}|^2 > delta_K'^2 + w_n^2 delta_v'^2`` for all ``w_n`` (38), with ``delta`` the distance
  of the centre to the nearest box edge (40).

Implementation (what this module does, as the paper states it; no LMI solver is needed because the
theorems are frequency-domain conditions): the conditions are evaluated with the ideal fractional
controller's frequency response on a log grid of ``w`` and, for Theorem 2, with the centres on a
rectangular grid of the box (Remark 1). Condition (1) is checked per grid node with the Nyquist
criterion on ``1 + C M G_p`` (open loop stable: ``v0 > 0``, ``C`` has no RHP poles): the closed loop is
stable iff the phase of ``1 + L(jw)`` has no net change over ``w`` in (0, inf). The stable region
(paper 2 Fig. 8) is the set of upper corners ``(K_hi, v_hi)`` whose box ``[0, K_hi] x [0, v_hi]``
(including free motion, Remark 2) passes both conditions.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.design.force import PAPER2_TABLE3, OneDofRobot
from controller.errors import AnalysisError


def _grid(w_band: tuple[float, float], n: int) -> np.ndarray:
    return np.logspace(math.log10(w_band[0]), math.log10(w_band[1]), n)


def loop_x(controller: Callable[[Any], Any], eps: float, w: np.ndarray) -> np.ndarray:
    """``X(jw) = 1 + C(jw) M(jw)`` of Theorem 1."""
    s = 1j * np.asarray(w, dtype=float)
    return 1.0 + np.asarray(controller(s), dtype=complex) / (1.0 + eps * s) ** 2


def normalised_denominator(x: np.ndarray, w: np.ndarray, robot: OneDofRobot, K: float, v: float) -> np.ndarray:
    """``D_{K,v}(w_n)`` (see module docstring) for environment ``K`` [N/m], ``v`` [N s/m]."""
    w0 = robot.w0
    wn = np.asarray(w, dtype=float) / w0
    kp = K / (robot.m * w0**2)
    vp = v / (robot.m * w0)
    v0p = robot.v0_over_m / w0
    return (x.real - wn**2 + kp) + 1j * (x.imag + (v0p + vp) * wn)


def closed_loop_stable(controller: Callable[[Any], Any], robot: OneDofRobot, eps: float, K: float, v: float,
                       w_band: tuple[float, float] = (1e-3, 1e5), n: int = 4000) -> bool:
    """Nyquist test of ``H = L / (1 + L)``, ``L = C M G_p(K, v)``, with the open loop stable.

    The log grid is densified around the environment resonance and then refined wherever the phase
    of ``1 + L`` moves more than 0.3 rad between neighbours, so lightly damped resonances are not
    skipped by the unwrapping.
    """
    if not robot.v0_over_m + v / robot.m > 0.0:
        raise AnalysisError("closed-loop stability test needs a damped open loop (v0 + v > 0): the undamped "
                            "link has poles on the imaginary axis")
    plant = robot.plant(K, v)
    w_r = math.sqrt(robot.w0**2 + K / robot.m)
    half = 10.0 * (robot.v0_over_m + v / robot.m) + 1e-3 * w_r
    w = np.union1d(_grid(w_band, n), np.linspace(max(w_band[0], w_r - half), w_r + half, 2001))

    def f(ws: np.ndarray) -> np.ndarray:
        s = 1j * ws
        return 1.0 + np.asarray(controller(s), dtype=complex) / (1.0 + eps * s) ** 2 * plant(s)

    val = f(w)
    for _ in range(30):
        jump = np.abs(np.angle(val[1:] / val[:-1]))
        bad = np.nonzero(jump > 0.3)[0]
        if bad.size == 0:
            break
        mids = np.sqrt(w[bad] * w[bad + 1])
        w = np.insert(w, bad + 1, mids)
        val = np.insert(val, bad + 1, f(mids))
    # 1 + L is real at w = 0 and w -> inf, so the phase change is a multiple of pi; the closed loop has
    # -2 * change / (2 pi) = -change / pi more RHP poles than the (stable) open loop: stable iff change = 0
    total = float(np.sum(np.angle(val[1:] / val[:-1])))
    return bool(abs(total) < math.pi / 2.0)


def pairwise_condition(controller: Callable[[Any], Any], robot: OneDofRobot, eps: float,
                       a: tuple[float, float], b: tuple[float, float],
                       w_band: tuple[float, float] = (1e-3, 1e5), n: int = 20000) -> float:
    """Minimum over ``w`` of the left side of (37) for environments ``a = (K, v)`` and ``b``, normalised.

    Returns ``min_w Re(D_a conj(D_b)) / (|D_a| |D_b|)`` = min cos(phase difference): > 0 means (36) holds.
    """
    w = _grid(w_band, n)
    x = loop_x(controller, eps, w)
    da = normalised_denominator(x, w, robot, *a)
    db = normalised_denominator(x, w, robot, *b)
    return float(np.min((da * np.conj(db)).real / (np.abs(da) * np.abs(db))))


def max_phase_difference_deg(controller: Callable[[Any], Any], robot: OneDofRobot, eps: float,
                             a: tuple[float, float], b: tuple[float, float],
                             w_band: tuple[float, float] = (1e-3, 1e5), n: int = 20000) -> float:
    """``max_w |arg D_a - arg D_b|`` [deg] (paper 2 Fig. 9); (34) needs < 90."""
    w = _grid(w_band, n)
    x = loop_x(controller, eps, w)
    d = normalised_denominator(x, w, robot, *a) / normalised_denominator(x, w, robot, *b)
    return float(np.max(np.abs(np.degrees(np.angle(d)))))


@dataclass(frozen=True)
class QuadraticStabilityRegion:
    """The stable region of paper 2 Fig. 8 on a grid.

    Attributes
    ----------
    K_grid, v_grid : numpy.ndarray
        Grid of environment stiffness [N/m] and damping [N s/m] (both start at 0).
    box_ok : numpy.ndarray
        ``box_ok[i, j]``: the box ``[0, K_grid[i]] x [0, v_grid[j]]`` passes Theorem 2 and every model
        in it is stable.
    theorem2_ok : numpy.ndarray
        Theorem 2 condition (38) alone, per box.
    model_stable : numpy.ndarray
        Closed-loop stability of each node ``(K_grid[i], v_grid[j])``.
    """

    K_grid: np.ndarray
    v_grid: np.ndarray
    box_ok: np.ndarray
    theorem2_ok: np.ndarray
    model_stable: np.ndarray

    def contains(self, K: float, v: float) -> bool:
        """Whether ``[0, K] x [0, v]`` lies in a verified box (the smallest grid box covering it)."""
        if K < 0 or v < 0 or K > self.K_grid[-1] or v > self.v_grid[-1]:
            return False
        i = int(np.searchsorted(self.K_grid, K - 1e-12 * max(1.0, K)))
        j = int(np.searchsorted(self.v_grid, v - 1e-12 * max(1.0, v)))
        return bool(self.box_ok[i, j])

    def all_inside(self, impedances: Sequence[tuple[float, float]]) -> bool:
        """Whether one verified box contains free motion and all ``(K, v)`` given."""
        if not impedances:
            return bool(self.box_ok[0, 0])
        return self.contains(max(k for k, _ in impedances), max(v for _, v in impedances))


def quadratic_stability_region(controller: Callable[[Any], Any], robot: OneDofRobot, eps: float, *,
                               K_max: float = 20.0, v_max: float = 0.5, n_K: int = 41, n_v: int = 11,
                               w_band: tuple[float, float] = (1e-2, 1e4),
                               n_w: int = 3000) -> QuadraticStabilityRegion:
    """Evaluate Theorem 2 on every box ``[0, K_hi] x [0, v_hi]`` of a grid (paper 2 Fig. 8).

    Parameters
    ----------
    controller : callable
        ``s -> C(s)`` (e.g. `controller.design.force.DalphaDesign.c_prime_ideal`).
    robot : OneDofRobot
        Model (``w0``, ``m``, ``v0/m``).
    eps : float
        Inner-loop time constant [s].
    K_max, v_max : float, optional
        Extent of the grid [N/m], [N s/m].
    n_K, n_v : int, optional
        Grid points (including 0).
    w_band, n_w : optional
        Frequency grid [rad/s] of condition (38).

    Returns
    -------
    QuadraticStabilityRegion
    """
    if n_K < 2 or n_v < 2 or K_max <= 0 or v_max <= 0:
        raise AnalysisError("quadratic stability: need K_max, v_max > 0 and at least 2 grid points each")
    K_grid = np.linspace(0.0, K_max, n_K)
    v_grid = np.linspace(0.0, v_max, n_v)
    w0, m = robot.w0, robot.m
    dk = (K_grid[1] - K_grid[0]) / (m * w0**2)    # normalised grid steps
    dv = (v_grid[1] - v_grid[0]) / (m * w0)
    w = _grid(w_band, n_w)
    wn = w / w0
    x = loop_x(controller, eps, w)
    # |D|^2 at every node: shape (n_K, n_v, n_w)
    re = (x.real - wn**2)[None, None, :] + (np.arange(n_K) * dk)[:, None, None]
    im = (x.imag + (robot.v0_over_m / w0) * wn)[None, None, :] + (np.arange(n_v) * dv)[None, :, None] * wn
    d2 = re**2 + im**2
    # allowed delta_K'^2 at node (i, j) for a delta_v' of q grid steps: min_w (|D|^2 - w_n^2 (q dv)^2)
    q_max = (n_v - 1) // 2
    allowed = np.empty((n_K, n_v, q_max + 1))
    for q in range(q_max + 1):
        allowed[:, :, q] = np.min(d2 - (wn * q * dv) ** 2, axis=2)
    model_stable = np.array([[closed_loop_stable(controller, robot, eps, K, v)
                              for v in v_grid] for K in K_grid])
    theorem2_ok = np.zeros((n_K, n_v), dtype=bool)
    box_ok = np.zeros((n_K, n_v), dtype=bool)
    ii = np.arange(n_K)
    jj = np.arange(n_v)
    for a in range(n_K):
        dK_idx = np.minimum(ii[: a + 1], a - ii[: a + 1])            # centre i in box [0, a]
        for b in range(n_v):
            dv_idx = np.minimum(jj[: b + 1], b - jj[: b + 1])
            need = (dK_idx * dk)[:, None] ** 2
            have = allowed[: a + 1, : b + 1, :][np.arange(a + 1)[:, None], np.arange(b + 1)[None, :], dv_idx[None, :]]
            theorem2_ok[a, b] = bool(np.all(have > need))
            box_ok[a, b] = theorem2_ok[a, b] and bool(np.all(model_stable[: a + 1, : b + 1]))
    return QuadraticStabilityRegion(K_grid=K_grid, v_grid=v_grid, box_ok=box_ok, theorem2_ok=theorem2_ok,
                                    model_stable=model_stable)


def table3_check(controller: Callable[[Any], Any], robot: OneDofRobot, eps: float,
                 table: Sequence[tuple[float, float, float]] = PAPER2_TABLE3) -> dict[str, Any]:
    """Pairwise Theorem 1 over free motion and Table 3's impedances, and each model's stability.

    Returns
    -------
    dict
        ``all_stable``, ``min_cos`` (worst pair of (37), normalised; > 0 passes),
        ``max_phase_difference_deg`` (worst pair; < 90 passes), ``passes``.
    """
    envs = [(0.0, 0.0)] + [(K, v) for _, K, v in table]
    stable = [closed_loop_stable(controller, robot, eps, K, v) for K, v in envs]
    worst = min(pairwise_condition(controller, robot, eps, a, b) for i, a in enumerate(envs) for b in envs[i + 1:])
    phase = max(max_phase_difference_deg(controller, robot, eps, a, b)
                for i, a in enumerate(envs) for b in envs[i + 1:])
    return {"all_stable": all(stable), "min_cos": worst, "max_phase_difference_deg": phase,
            "passes": all(stable) and worst > 0.0}
