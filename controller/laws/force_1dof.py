"""Tip-position / contact-force law of the 1-DOF flexible link (paper 2 Sec. 3, 4.4-4.6).

Per sample (measured ``theta_m, Gamma_c``; command ``q``):

1. Tip estimate (24): ``theta_l = theta_m - Gamma_c / c``.
2. References (stages 1-2, free motion): tip trajectory ``theta_l^d`` (rest-to-rest), the
   feedforward (30) ``theta_m^d = theta_l^d + v0/(m w0^2) dtheta_l^d + ddtheta_l^d / w0^2`` and the
   prefilter ``F(s) = M(s) = 1/(1 + eps s)^2`` on the tip reference (Lemma 1: then
   ``theta_l = M theta_l^d`` in free motion).
3. Outer controller on ``e = F theta_l^d - theta_l``: ``D^alpha`` (43) ``k_f s^alpha/(1 + mu s)^2``
   implemented as in Sec. 4.6: ``e -> k_f/(1 + mu s)^2`` (Tustin) ``-> s^alpha`` (Grunwald-Letnikov,
   short memory N, (72)-(73)); or the PD comparator (42) ``(k_d s + k_p)/(1 + mu s)^2`` (Tustin).
   Motor reference ``theta_m* = theta_m^d + y_c``.
4. Inner loop (`InnerLoopPid`): ``q = C1 (theta_m* - theta_m) - C2 theta_m + Gamma_c / gain`` (25),
   saturated at ``+-V_s`` with anti-windup.

Contact and force control (Sec. 3.4-3.5), the stage index is recorded (`signals` ``stage``):

* stage 1 -- free motion; contact detection (67) ``|Gamma_c^d - Gamma_c| > gamma`` with the desired
  coupling torque ``Gamma_c^d = M(s) c (theta_m^d - theta_l^d)`` of the references (6). The paper
  computes ``Gamma_c^d`` from the references by (6); we also pass it through ``M(s)``: by Lemma 1 the
  free-motion angles are ``M`` times their references, so this is the torque the robot really
  transmits in free motion and ``gamma`` only has to cover model errors, friction and noise (without
  it, fast moves trip the detector at their start, when the inner loop lags the references).
* stage 2 -- contact detected at ``t1``: detection off, keep following the trajectory until the
  measured torque reaches the commanded ``Gamma_ref``.
* stage 3 -- at ``t2``: ``theta_l^d = theta_l(t2)``, prefilter removed, ``theta_m^d = theta_l^d +
  Gamma_ref / c``; held until the steady-state test (68) ``sigma(Gamma_c)/|mean(Gamma_c)| < Lambda``
  over the window ``[t - Delta, t]`` holds.
* stage 4 -- at ``t3``: if ``|mean Gamma_c - Gamma_ref| > force_tolerance |Gamma_ref|``,
  ``theta_l^d = theta_l(t3)`` and ``theta_m^d = theta_l^d + Gamma_ref / c`` (paper 2 prints
  ``theta_l^d + Gamma_c^d`` in stage 4, a dropped ``/c``: by (6) the torque is ``c`` times the
  angle difference, as in stage 3). The paper applies this update once; against a compliant
  environment one update removes only the fraction ``K l^2 / (c + K l^2)`` of the error (the tip moves
  with the motor), so we repeat the stage-4 update after each new steady state while the error exceeds
  the tolerance, at most ``max_refinements`` times, and keep monitoring afterwards (a new full
  window passing (68) with a torque off by more than the tolerance triggers a further update). ``theta_l(t3)`` is the window mean of the tip
  estimate (the strain gauge is noisy).

A rebound (losing contact) changes nothing: the controller is the same in all stages, designed for
quadratic stability of the switching free/contact system (Theorems 1-2).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from controller.errors import ControlLawError
from controller.law import COMMANDS_1DOF, MEASURED_1DOF
from controller.laws.filters import InnerLoopCoefficients, InnerLoopPid, TustinFilter
from controller.laws.robots import Robot1Dof
from controller.trajectory import RestToRestTrajectory

logger = logging.getLogger(__name__)

__all__ = ["Force1DofLaw", "FractionalDerivative", "STAGES"]

STAGES: dict[int, str] = {
    1: "free motion (contact detection on)",
    2: "contact detected, following the trajectory until Gamma_ref is reached",
    3: "holding references set at t2 until the steady-state test (68)",
    4: "fine adjustment of the references after the steady state (t3)",
}


class FractionalDerivative(Protocol):
    """What the law needs from `controller.fractional.grunwald.GrunwaldLetnikovFilter`."""

    def step(self, x: float) -> float: ...

    def reset(self, x0: float | None = None) -> None: ...


class Force1DofLaw:
    """Tip tracking and contact-force control of paper 2 (see the module docstring).

    Parameters
    ----------
    robot : Robot1Dof
        The controller's model of the robot.
    trajectory : RestToRestTrajectory
        One-axis tip trajectory ``theta_l^d``.
    inner : InnerLoopDesign-like
        Inner-loop design (fields ``a2 a1 a0 b2 b1 b0 h gain eps``).
    sample_time : float
        Ts [s].
    gain_num, gain_den : sequence of float
        Continuous ``num/den`` of the rational part of the outer controller, from the tip error to
        the input of ``derivative``: ``k_f/(1 + mu s)^2`` for D^alpha, ``(k_d s + k_p)/(1+mu s)^2``
        for PD.
    derivative : FractionalDerivative or None
        Real-time ``s^alpha`` (Grunwald-Letnikov) applied after the rational part; ``None`` for PD.
    torque_ref : float
        Commanded coupling torque ``Gamma_ref`` [N m] (paper 2 experiment 2: 0.1).
    gamma : float
        Contact-detection threshold of (67) [N m].
    window : float
        Length ``Delta`` of the steady-state window of (68) [s].
    Lambda : float
        Threshold of (68).
    force_tolerance : float
        Relative torque error below which no (further) stage-4 update is made.
    max_refinements : int
        Maximum number of stage-4 updates.
    prefilter_eps : float, optional
        ``eps`` of the prefilter ``F = M``; default ``inner.eps``.
    name : str
        Name reported in logs.
    """

    measured: tuple[str, ...] = MEASURED_1DOF
    commands: tuple[str, ...] = COMMANDS_1DOF

    def __init__(
        self,
        *,
        robot: Robot1Dof,
        trajectory: RestToRestTrajectory,
        inner: InnerLoopCoefficients,
        sample_time: float,
        gain_num: Sequence[float],
        gain_den: Sequence[float],
        derivative: FractionalDerivative | None,
        torque_ref: float = 0.1,
        gamma: float = 0.02,
        window: float = 0.25,
        Lambda: float = 0.02,
        force_tolerance: float = 0.005,
        max_refinements: int = 10,
        prefilter_eps: float | None = None,
        name: str = "force-1dof",
    ) -> None:
        if trajectory.n_axes != 1:
            raise ControlLawError(
                f"the 1-DOF law needs a 1-axis tip trajectory theta_l^d, got {trajectory.n_axes} axes"
            )
        if not sample_time > 0.0:
            raise ControlLawError(f"sample_time = {sample_time!r} s, it must be > 0")
        for label, value in (("gamma", gamma), ("window", window), ("Lambda", Lambda),
                             ("force_tolerance", force_tolerance)):
            if not (math.isfinite(value) and value > 0.0):
                raise ControlLawError(f"{label} = {value!r} must be a positive number")
        if torque_ref == 0.0 or not math.isfinite(torque_ref):
            raise ControlLawError(f"torque_ref = {torque_ref!r} N m must be a non-zero number")
        self.name = name
        self.robot = robot
        self.sample_time = float(sample_time)
        self.trajectory = trajectory
        self.torque_ref = float(torque_ref)
        self.gamma = float(gamma)
        self.Lambda = float(Lambda)
        self.force_tolerance = float(force_tolerance)
        self.max_refinements = int(max_refinements)
        self._c = robot.c
        w0 = robot.w0
        self._ff1 = robot.v0 / (robot.m * w0 * w0)
        self._ff2 = 1.0 / (w0 * w0)
        eps = float(inner.eps) if prefilter_eps is None else float(prefilter_eps)
        self._prefilter = TustinFilter([1.0], [eps * eps, 2.0 * eps, 1.0], self.sample_time)
        self._torque_filter = TustinFilter([1.0], [eps * eps, 2.0 * eps, 1.0], self.sample_time)
        self._rational = TustinFilter(gain_num, gain_den, self.sample_time)
        self._derivative = derivative
        self._pid = InnerLoopPid(inner, self.sample_time, robot.V_s)
        n_win = max(2, int(round(window / self.sample_time)))
        self._win_n = n_win
        self._win_g = np.zeros(n_win)
        self._win_l = np.zeros(n_win)
        self._ref = np.zeros((3, 1))
        self.reset()

    # -- ControlLaw --------------------------------------------------------------------------------
    def reset(self) -> None:
        """Return to the just-constructed state (bit-identical reruns)."""
        self._prefilter.reset()
        self._torque_filter.reset()
        self._rational.reset()
        if self._derivative is not None:
            self._derivative.reset()
        self._pid.reset()
        self.stage = 1
        self.t_contact = math.nan
        self.t_reached = math.nan
        self.t_steady = math.nan
        self.refinements = 0
        self.settled = False
        self._hold_l = 0.0
        self._hold_m = 0.0
        self._win_g.fill(0.0)
        self._win_l.fill(0.0)
        self._win_i = 0
        self._win_count = 0
        self._sum_g = 0.0
        self._sum_g2 = 0.0
        self._sum_l = 0.0
        self._thl = 0.0
        self._thm_star = 0.0
        self._r = 0.0
        self._yc = 0.0
        self._gd = 0.0

    def step(self, t: float, measured: np.ndarray, out: np.ndarray) -> None:
        """Command ``q`` [V] of the sample at ``t`` (see the module docstring)."""
        thm = float(measured[0])
        gc = float(measured[1])
        c = self._c
        thl = thm - gc / c
        stage = self.stage
        if stage <= 2:
            ref = self._ref
            self.trajectory.sample(t, ref)
            thd = float(ref[0, 0])
            thmd = thd + self._ff1 * float(ref[1, 0]) + self._ff2 * float(ref[2, 0])
            r = self._prefilter.step(thd)
            gd = self._torque_filter.step(c * (thmd - thd))
            self._gd = gd
            if stage == 1:
                if abs(gd - gc) > self.gamma:
                    self.stage = stage = 2
                    self.t_contact = t
                    logger.info("%s: contact detected at t = %.4f s (|Gamma_d - Gamma_c| = %.4g > %.4g)",
                                self.name, t, abs(gd - gc), self.gamma)
            if stage == 2 and gc * self.torque_ref >= self.torque_ref * self.torque_ref:
                self.stage = 3
                self.t_reached = t
                self._hold_l = thl
                self._hold_m = thl + self.torque_ref / c
                self._window_clear()
                logger.info("%s: Gamma_ref reached at t = %.4f s, theta_l^d := %.5f rad",
                            self.name, t, thl)
        else:
            self._window_push(gc, thl)
            if self._win_count >= self._win_n:
                n = self._win_n
                mean = self._sum_g / n
                var = self._sum_g2 / n - mean * mean
                sd = math.sqrt(var) if var > 0.0 else 0.0
                if mean != 0.0 and sd / abs(mean) < self.Lambda:
                    self._on_steady(t, mean, self._sum_l / n)
        if self.stage >= 3:
            r = self._hold_l
            thmd = self._hold_m
        e = r - thl
        y = self._rational.step(e)
        if self._derivative is not None:
            y = self._derivative.step(y)
        thm_star = thmd + y
        out[0] = self._pid.step(thm_star, thm, gc)
        self._thl = thl
        self._thm_star = thm_star
        self._r = r
        self._yc = y

    signal_names: tuple[str, ...] = (
        "stage", "theta_l_est", "theta_l_ref", "theta_m_ref", "y_c", "Gamma_d", "refinements", "saturated",
    )
    """Names of `read_signals`' entries (and the keys of `signals`)."""

    def read_signals(self, out: np.ndarray) -> None:
        """Write the internal signals of the last sample into ``out`` (order: `signal_names`), no allocation."""
        out[0] = self.stage
        out[1] = self._thl
        out[2] = self._r
        out[3] = self._thm_star
        out[4] = self._yc
        out[5] = self._gd
        out[6] = self.refinements
        out[7] = self._pid.saturated

    def signals(self) -> dict[str, float]:
        """Recorded internal signals: ``stage`` (1-4), tip estimate, references, controller output."""
        values = np.zeros(len(self.signal_names))
        self.read_signals(values)
        return dict(zip(self.signal_names, values.tolist()))

    # -- internals ---------------------------------------------------------------------------------
    def _window_clear(self) -> None:
        self._win_i = 0
        self._win_count = 0
        self._sum_g = 0.0
        self._sum_g2 = 0.0
        self._sum_l = 0.0

    def _window_push(self, g: float, thl: float) -> None:
        i = self._win_i
        if self._win_count >= self._win_n:
            og = float(self._win_g[i])
            self._sum_g -= og
            self._sum_g2 -= og * og
            self._sum_l -= float(self._win_l[i])
        else:
            self._win_count += 1
        self._win_g[i] = g
        self._win_l[i] = thl
        self._sum_g += g
        self._sum_g2 += g * g
        self._sum_l += thl
        self._win_i = i + 1 if i + 1 < self._win_n else 0

    def _on_steady(self, t: float, mean_g: float, mean_l: float) -> None:
        """Steady state (68) over a full window: stage-4 update, or (re)confirm the force.

        The monitoring goes on after the force is reached: every new full window that passes (68)
        is checked again, so a slow drift (friction, a transient that passed (68) early) triggers a
        further update (up to ``max_refinements`` in total).
        """
        if self.stage == 3:
            self.t_steady = t
        self.stage = 4
        err = abs(mean_g - self.torque_ref)
        if err <= self.force_tolerance * abs(self.torque_ref) or self.refinements >= self.max_refinements:
            if not self.settled:
                logger.info("%s: force settled at t = %.4f s, Gamma_c = %.5g N m (ref %.5g)",
                            self.name, t, mean_g, self.torque_ref)
            self.settled = True
            self._window_clear()
            return
        self.settled = False
        self.refinements += 1
        self._hold_l = mean_l
        self._hold_m = mean_l + self.torque_ref / self._c
        self._window_clear()
        logger.info("%s: stage-4 update %d at t = %.4f s: Gamma_c = %.5g N m, theta_l^d := %.5f rad",
                    self.name, self.refinements, t, mean_g, mean_l)
