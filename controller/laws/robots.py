"""Robot parameters the control laws are built from (the controller's own model of the robot).

These are the values the *controller* assumes; the plant FMU has its own (possibly different) values,
so model-mismatch studies override these by keyword in `controller.registry.make_law`.

Sources
-------
* `Robot2Dof`: paper 1, Table I (motors) and Table II (link). Paper 1 gives no amplifier saturation;
  ``V_s`` = 1.2 V is paper 2's Table 2 value for the same PMA-5A motor sets (same J = 6.2e-3 kg m^2,
  v = 30.4e-3 N m s, n = 100, Coulomb friction 0.4-0.48 V), the lab's own rig. With it, (57)'s
  noisy command reaches the limit in the Sec. VI-G experiment, as the paper reports, while FOC and
  PD (65) stay below it.
* `Robot1Dof`: paper 2, Tables 1 and 2 and identification (69). The link damping ``v0`` comes from
  (69): ``v0 / m = 0.6 1/s``. The link-side torque per volt is taken as ``n K_m = 0.3 N m/V`` (the
  value Table 4's inner-loop coefficients imply with ``J = 6.18e-3``: ``a0 gain / J = p^4``); Table 2's
  ``K^ = 0.21`` is inconsistent with Table 4 and is not used. ``V_s = 1.2 V`` (Table 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

__all__ = ["Robot1Dof", "Robot2Dof"]


@dataclass(frozen=True)
class Robot2Dof:
    """Parameters of the 2-DOF single-flexible-link robot of paper 1 (Tables I and II).

    Attributes
    ----------
    l, m_t, kappa, g : float
        Link length [m], tip mass [kg], link rotational stiffness [N m/rad], gravity [m/s^2].
    J1, J2, v1, v2 : float
        Link-side motor inertias [kg m^2] and viscous friction [N m s/rad].
    gain1, gain2 : float
        Link-side torque per amplifier volt ``n_i K_mi`` [N m/V].
    V_s : float
        Amplifier saturation [V] (paper 1 gives none: paper 2 Table 2's 1.2 V for the same motors).
    coulomb1, coulomb2 : float
        Coulomb friction torques at the link side [N m]: Table I's ``V_nlc n K_m`` = 0.48 x 100 x 0.003
        and 0.42 x 100 x 0.003 (the friction remedy's design, `controller.design.friction_cycle`).
    encoder_resolution : float
        Quantum of the joint-angle measurement [rad]: ``2 pi / (2000 x 100)``, the package's assumption
        of 500-line (2000-count) encoders on the motor shaft before the n = 100 gear.
    """

    l: float = 0.505
    m_t: float = 0.01
    kappa: float = 0.5686
    g: float = 9.81
    J1: float = 6.2e-3
    J2: float = 1.8e-3
    v1: float = 30.4e-3
    v2: float = 28.5e-3
    gain1: float = 100 * 0.003
    gain2: float = 100 * 0.003
    V_s: float = 1.2
    coulomb1: float = 0.48 * 100 * 0.003
    coulomb2: float = 0.42 * 100 * 0.003
    encoder_resolution: float = 2.0 * math.pi / (2000 * 100.0)

    @property
    def Ka(self) -> float:
        """``kappa / (m_t l^2)`` [1/s^2] (paper 1, after (4))."""
        return self.kappa / (self.m_t * self.l**2)

    @property
    def Kg(self) -> float:
        """``g / l`` [1/s^2]."""
        return self.g / self.l

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names accepted as keyword overrides."""
        return tuple(f.name for f in fields(cls))


@dataclass(frozen=True)
class Robot1Dof:
    """Parameters of the 1-DOF horizontal single-flexible-link robot of paper 2 (Tables 1, 2, (69)).

    Attributes
    ----------
    l, m, c, v0 : float
        Link length [m], tip mass [kg], link stiffness [N m/rad], link damping [N s/m] (``v0 = 0.6 m``).
    J, v : float
        Link-side motor inertia [kg m^2] and viscous friction [N m s/rad].
    gain : float
        Link-side torque per volt ``n K_m`` [N m/V] (0.3, see the module docstring).
    V_s : float
        Amplifier saturation [V] (Table 2: 1.2 V).
    """

    l: float = 0.505
    m: float = 9.98e-3
    c: float = 0.5686
    v0: float = 0.6 * 9.98e-3
    J: float = 6.18e-3
    v: float = 3.04e-2
    gain: float = 0.3
    V_s: float = 1.2

    @property
    def w0(self) -> float:
        """Free-motion natural frequency ``sqrt(c / (m l^2))`` [rad/s] (paper 2, (8))."""
        return math.sqrt(self.c / (self.m * self.l**2))

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names accepted as keyword overrides."""
        return tuple(f.name for f in fields(cls))
