"""Outer-loop controllers of paper 2 (1-DOF robot in free and constrained motion), Sec. 3.3.2.

Plant seen by the outer loop (tip-angle feedback, (21) and (29))::

    G_p(s, K, v) = w0^2 / (s^2 + (v0 + v)/m s + w0^2 + K/m),     M(s) = 1 / (1 + eps s)^2,

designed on the free-motion model ``K = v = 0`` with the complex condition (41)
``C(j w_c0) M(j w_c0) G_p(j w_c0, 0, 0) = -exp(j phi0)``. Its solution for the controller,
``chi`` (46), is shared by

* the D^alpha controller (43) ``k_f s^alpha / (1 + mu s)^2``: ``alpha = (2/pi) angle(chi)``,
  ``k_f = |chi| / w_c0^alpha`` (51), with ``angle(chi)`` taken modulo 2 pi (FIELD_NOTES);
* the PD controller (42) ``(k_d s + k_p) / (1 + mu s)^2``: ``k_p = Re chi``, ``k_d = Im chi / w_c0`` (47).

Both need ``0 < angle(chi) < pi`` (condition (48)). The PD equivalent must also satisfy ``k_p > -1``
(54) (the free-motion characteristic polynomial's constant term ``w0^2 (1 + k_p)`` must be positive);
for ``alpha > 1`` this is (55). At paper 2's specifications (phi0 = 60 deg, w_c0 = 30 rad/s,
mu = 0.01, eps = 1/60, w0 = 14.95 rad/s of Table 1, v0/m = 0.6 of (69)) the code gives
alpha = 1.611 and k_f = 0.0172 (0.0179 with alpha rounded to 1.6 as printed in (70): 0.018), and
k_p = -3.38 < -1: no PD equivalent exists, as the paper states after (70).

Choice for the missing PD equivalent: `design_pd_equivalent` returns a `PDEquivalent` with
``exists=False`` and the reason (so analyses can report it); with ``strict=True`` it raises
`NoPDEquivalentError` instead.
"""

from __future__ import annotations

import cmath
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np

from controller.errors import DesignError, NoPDEquivalentError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class OneDofRobot:
    """The single-link robot of paper 2 as the outer loop sees it.

    Attributes
    ----------
    l : float
        Link length [m].
    m : float
        Tip mass [kg].
    c : float
        Link stiffness ``3 E I / l`` [N m / rad].
    v0_over_m : float
        Link damping term ``v0 / m`` of (7) [1/s] ((69): 0.6).
    w0_override : float or None
        Use this vibration frequency instead of ``sqrt(c / (m l^2))`` (e.g. the identified 14.1).
    """

    l: float = 0.505
    m: float = 9.98e-3
    c: float = 0.5686
    v0_over_m: float = 0.6
    w0_override: float | None = None

    @property
    def w0(self) -> float:
        """``w0 = sqrt(c / (m l^2))`` [rad/s] (Table 1: 14.95) unless overridden."""
        if self.w0_override is not None:
            return float(self.w0_override)
        return math.sqrt(self.c / (self.m * self.l**2))

    def plant(self, K: float = 0.0, v: float = 0.0) -> Callable[[Any], Any]:
        """``s -> G_p(s, K, v)`` (21), vectorised; ``K`` [N/m], ``v`` [N s/m] of the environment."""
        w0sq, a1, km = self.w0**2, self.v0_over_m + v / self.m, K / self.m
        return lambda s: w0sq / (np.asarray(s, dtype=complex) ** 2 + a1 * np.asarray(s, dtype=complex) + w0sq + km)

    def plant_tf(self, K: float = 0.0, v: float = 0.0) -> control.TransferFunction:
        """``G_p(s, K, v)`` as a transfer function."""
        w0sq = self.w0**2
        return control.tf([w0sq], [1.0, self.v0_over_m + v / self.m, w0sq + K / self.m])


#: Paper 2 Table 1 (w0 = 14.95 rad/s from l, m, c) with the damping of the identified model (69).
PAPER2_TABLE1: OneDofRobot = OneDofRobot()
#: Paper 2 identified model (69): w0 = 14.1 rad/s, v0/m = 0.6.
PAPER2_EQ69: OneDofRobot = OneDofRobot(w0_override=14.1)
#: Paper 2 Table 3: (coupling torque [N m], K [N/m], v [N s/m]) of the foam object.
PAPER2_TABLE3: tuple[tuple[float, float, float], ...] = (
    (0.067, 6.60, 0.16), (0.076, 7.34, 0.17), (0.101, 8.48, 0.18),
    (0.145, 9.44, 0.19), (0.161, 9.67, 0.19), (0.183, 9.91, 0.20))


def design_chi(*, w_c0: float, phi_m_deg: float, mu: float, eps: float, robot: OneDofRobot) -> complex:
    """``chi`` of (46): the value ``C(j w_c0) (1 + j mu w_c0)^2`` required by (41)."""
    w0sq = robot.w0**2
    if not (math.isfinite(w_c0) and w_c0 > robot.w0):
        raise DesignError(f"w_c0 = {w_c0} rad/s is not above the link resonance w0 = {robot.w0:.3f} rad/s "
                          f"(required before (48)): choose w_c0 > {robot.w0:.2f}")
    jw = 1j * w_c0
    return (-cmath.exp(1j * math.radians(phi_m_deg)) * (1 + mu * jw) ** 2 * (1 + eps * jw) ** 2
            * (w0sq - w_c0**2 + robot.v0_over_m * jw) / w0sq)


def _chi_angle(chi: complex, w_c0: float, phi_m_deg: float) -> float:
    ang = cmath.phase(chi) % (2.0 * math.pi)
    if not 0.0 < ang < math.pi:
        raise DesignError(
            f"phi0 = {phi_m_deg} deg at w_c0 = {w_c0} rad/s violates the stability condition (48) "
            f"(angle(chi) = {math.degrees(ang):.1f} deg not in (0, 180)): lower phi0 or w_c0, or reduce mu / eps")
    return ang


@dataclass(frozen=True)
class DalphaDesign:
    """The D^alpha controller (43) ``C_f(s) = k_f s^alpha / (1 + mu s)^2`` of paper 2.

    Attributes
    ----------
    k_f, alpha, mu : float
        Controller parameters.
    w0 : float
        Link vibration frequency used [rad/s].
    eps : float
        Inner-loop time constant used [s].
    w_c0, phi_m_deg : float
        Specifications (free motion).
    chi : complex
        (46).
    robot : OneDofRobot
        Model used.
    c_prime_ideal : callable
        ``s -> C_f(s)`` vectorised.
    """

    k_f: float
    alpha: float
    mu: float
    w0: float
    eps: float
    w_c0: float
    phi_m_deg: float
    chi: complex
    robot: OneDofRobot = field(repr=False)
    c_prime_ideal: Callable[[Any], Any] = field(repr=False, compare=False)

    def summary(self) -> dict[str, Any]:
        """Plain-data summary."""
        return {"name": "dalpha", "params": {"k_f": self.k_f, "alpha": self.alpha, "mu": self.mu},
                "w0": self.w0, "eps": self.eps, "w_c0": self.w_c0, "phi_m_deg": self.phi_m_deg,
                "chi": [self.chi.real, self.chi.imag]}


@dataclass(frozen=True)
class PDEquivalent:
    """The PD controller (42) ``(k_d s + k_p) / (1 + mu s)^2`` meeting the same (phi0, w_c0).

    ``exists`` is False when (54) ``k_p > -1`` fails (the closed loop would be unstable whatever the
    margins at ``w_c0`` say); ``reason`` explains it.
    """

    k_p: float
    k_d: float
    mu: float
    w_c0: float
    phi_m_deg: float
    exists: bool
    reason: str
    robot: OneDofRobot = field(repr=False)

    def c_prime_ideal(self, s: Any) -> Any:
        """``s -> C_i(s)`` vectorised."""
        s = np.asarray(s, dtype=complex)
        return (self.k_d * s + self.k_p) / (1.0 + self.mu * s) ** 2

    def tf(self) -> control.TransferFunction:
        """``C_i(s)`` as a transfer function."""
        return control.tf([self.k_d, self.k_p], [self.mu**2, 2.0 * self.mu, 1.0])

    def summary(self) -> dict[str, Any]:
        """Plain-data summary."""
        return {"name": "pd", "params": {"k_p": self.k_p, "k_d": self.k_d, "mu": self.mu},
                "w_c0": self.w_c0, "phi_m_deg": self.phi_m_deg, "exists": self.exists, "reason": self.reason}


def _robot(robot: OneDofRobot | None, w0: float | None, v0_over_m: float | None) -> OneDofRobot:
    r = PAPER2_TABLE1 if robot is None else robot
    if w0 is not None or v0_over_m is not None:
        r = OneDofRobot(l=r.l, m=r.m, c=r.c, v0_over_m=r.v0_over_m if v0_over_m is None else v0_over_m,
                        w0_override=r.w0_override if w0 is None else w0)
    return r


def design_dalpha(*, w_c0: float = 30.0, phi_m_deg: float = 60.0, mu: float = 0.01, eps: float = 1.0 / 60.0,
                  w0: float | None = None, v0_over_m: float | None = None, robot: OneDofRobot | None = None,
                  alpha_decimals: int | None = None) -> DalphaDesign:
    """Tune the D^alpha controller (43) by (46), (51).

    Parameters
    ----------
    w_c0 : float, optional
        Free-motion gain crossover [rad/s] (paper 2: 30).
    phi_m_deg : float, optional
        Free-motion phase margin phi0 [deg] (paper 2: 60).
    mu : float, optional
        Filter time constant [s] (0.01).
    eps : float, optional
        Inner-loop time constant [s] (1/60).
    w0, v0_over_m : float, optional
        Override the robot's vibration frequency / damping (e.g. ``w0=14.1`` of (69)).
    robot : OneDofRobot, optional
        Default `PAPER2_TABLE1`.
    alpha_decimals : int, optional
        Round alpha to this many decimals before computing ``k_f`` (paper 2 rounded to 1.6).

    Returns
    -------
    DalphaDesign
    """
    r = _robot(robot, w0, v0_over_m)
    chi = design_chi(w_c0=w_c0, phi_m_deg=phi_m_deg, mu=mu, eps=eps, robot=r)
    alpha = 2.0 / math.pi * _chi_angle(chi, w_c0, phi_m_deg)
    if alpha_decimals is not None:
        alpha = round(alpha, alpha_decimals)
    k_f = abs(chi) / w_c0**alpha

    def ideal(s: Any) -> Any:
        s = np.asarray(s, dtype=complex)
        return k_f * s**alpha / (1.0 + mu * s) ** 2

    return DalphaDesign(k_f=k_f, alpha=alpha, mu=mu, w0=r.w0, eps=eps, w_c0=w_c0, phi_m_deg=phi_m_deg, chi=chi,
                        robot=r, c_prime_ideal=ideal)


def design_pd_equivalent(*, w_c0: float = 30.0, phi_m_deg: float = 60.0, mu: float = 0.01,
                         eps: float = 1.0 / 60.0, w0: float | None = None, v0_over_m: float | None = None,
                         robot: OneDofRobot | None = None, strict: bool = False) -> PDEquivalent:
    """Tune the PD controller (42) by (47) and check its existence condition (54)-(55).

    Parameters
    ----------
    w_c0, phi_m_deg, mu, eps, w0, v0_over_m, robot
        As `design_dalpha`.
    strict : bool, optional
        Raise `NoPDEquivalentError` instead of returning ``exists=False``.

    Returns
    -------
    PDEquivalent
    """
    r = _robot(robot, w0, v0_over_m)
    chi = design_chi(w_c0=w_c0, phi_m_deg=phi_m_deg, mu=mu, eps=eps, robot=r)
    ang = _chi_angle(chi, w_c0, phi_m_deg)
    k_p, k_d = chi.real, chi.imag / w_c0
    alpha = 2.0 / math.pi * ang
    if k_p > -1.0:
        exists, reason = True, f"k_p = {k_p:.4g} > -1 (54) holds"
    else:
        reason = (f"no PD equivalent: k_p = {k_p:.4g} <= -1 violates (54) (for alpha = {alpha:.3f} > 1 this is (55): "
                  f"k_f w_c0^alpha = {abs(chi):.4g} is not below -1/cos(pi alpha/2) = "
                  f"{-1.0 / math.cos(math.pi * alpha / 2):.4g}); the free-motion loop would be unstable. "
                  "Lower w_c0 or phi0 to get a PD controller, or use the D^alpha controller")
        exists = False
        if strict:
            raise NoPDEquivalentError(reason)
        logger.info("%s", reason)
    return PDEquivalent(k_p=k_p, k_d=k_d, mu=mu, w_c0=w_c0, phi_m_deg=phi_m_deg, exists=exists, reason=reason,
                        robot=r)
