"""Attitude-dependent part of the outer controller of paper 1: D_c0 and omega^2(phi20*) ((40), (43)-(45)).

At a target attitude ``phi20*`` the equilibrium of (1)-(4) has ``theta10* = phi10*`` and
``theta20* = phi20* + arcsin((Kg/Ka) cos phi20*)``. Condition (39) with (42) gives
``D_c0 = diag(Ka cos(theta20*)/cos(phi20*), Ka cos(theta20* - phi20*) - Kg sin(phi20*))`` (43), and
(44) says both entries are the same number, written in closed form as (45)::

    omega^2(phi20*) = omega0^2 (sqrt(1 + (varpi sin phi20*)^2) - varpi sin phi20*),
    omega0^2 = sqrt(Ka^2 - Kg^2),  varpi = Kg / omega0^2,

with ``Ka = kappa / (m_t l^2)`` and ``Kg = g / l``. For paper 1's antenna (Table II) this gives
``omega0^2 = 222.1`` and ``varpi = 0.0875``; the paper prints 222.6 and 0.0873 in (55) (0.2 % apart,
rounding of Table II). `PAPER1_EQ55` carries the printed constants so designs reproduce (56)-(59).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.errors import DesignError

#: Standard gravity used by paper 1 [m/s^2].
G_STANDARD: float = 9.81


def robot_constants(l: float, m_t: float, kappa: float, g: float = G_STANDARD) -> tuple[float, float]:
    """``(Ka, Kg) = (kappa / (m_t l^2), g / l)`` of paper 1 (1)-(2).

    Parameters
    ----------
    l : float
        Link length [m] (Table II: 0.505).
    m_t : float
        Tip mass [kg] (0.01).
    kappa : float
        Rigidity constant ``3 E I / l`` [N m] (0.5686).
    g : float, optional
        Gravity [m/s^2].

    Returns
    -------
    tuple of float
        ``(Ka, Kg)`` [1/s^2].
    """
    for name, value in (("l", l), ("m_t", m_t), ("kappa", kappa)):
        if not (math.isfinite(value) and value > 0.0):
            raise DesignError(f"robot constants: {name} = {value!r} must be positive")
    return kappa / (m_t * l * l), g / l


def omega2(phi20: float, Ka: float, Kg: float) -> float:
    """``omega^2(phi20*)`` of paper 1 (45) [1/s^2] (= each diagonal entry of D_c0 (43)).

    Parameters
    ----------
    phi20 : float
        Target tip attitude ``phi20*`` [rad].
    Ka, Kg : float
        Robot constants [1/s^2] (see `robot_constants`); requires ``Ka > Kg`` (the link holds its
        own tip against gravity).

    Returns
    -------
    float
    """
    if not Ka > abs(Kg):
        raise DesignError(f"omega^2: Ka = {Ka} must exceed Kg = {Kg} (link too soft to hold the tip)")
    w0_sq = math.sqrt(Ka * Ka - Kg * Kg)
    return omega2_from_constants(phi20, w0_sq, Kg / w0_sq)


def omega2_from_constants(phi20: float, w0_sq: float, varpi: float) -> float:
    """(45) written with its two constants, e.g. paper 1 (55): ``w0_sq = 222.6``, ``varpi = 0.0873``."""
    x = varpi * math.sin(phi20)
    return w0_sq * (math.sqrt(1.0 + x * x) - x)


def equilibrium_motor_attitude(phi20: float, Ka: float, Kg: float) -> float:
    """Motor attitude ``theta20* = phi20* + arcsin((Kg/Ka) cos phi20*)`` at rest (paper 1, after (43))."""
    return phi20 + math.asin(Kg / Ka * math.cos(phi20))


def dc0_matrix(phi0: tuple[float, float], theta0: tuple[float, float], Ka: float, Kg: float) -> np.ndarray:
    """General ``D_c0`` tuning law (40) at a target ``(phi1*, phi2*)``, ``(theta1*, theta2*)``.

    At the rest equilibrium (``theta1* = phi1*``, ``theta2*`` from `equilibrium_motor_attitude`) it
    reduces to ``omega^2(phi20*) I`` ((43)-(44)).
    """
    phi1, phi2 = phi0
    th1, th2 = theta0
    m1 = math.sin(th1 - phi1) * math.sin(phi2) * math.cos(th2)
    m2 = math.sin(phi2) * math.sin(th2) + math.cos(th1 - phi1) * math.cos(phi2) * math.cos(th2)
    m3 = math.cos(th1 - phi1) * math.cos(th2) / math.cos(phi2)
    return Ka * np.array([[m3, -m1 / math.cos(phi2) ** 2],
                          [m1, m2 - Kg / Ka * math.sin(phi2)]])


@dataclass(frozen=True)
class AttitudeRobot:
    """The two constants of (45) that the outer-loop design needs.

    Attributes
    ----------
    w0_sq : float
        ``omega0^2 = sqrt(Ka^2 - Kg^2)`` [1/s^2].
    varpi : float
        ``Kg / omega0^2`` [-].
    Ka, Kg : float
        Robot constants [1/s^2] (``Ka`` also scales S_u2 (62)).
    """

    w0_sq: float
    varpi: float
    Ka: float
    Kg: float

    @classmethod
    def from_constants(cls, Ka: float, Kg: float) -> "AttitudeRobot":
        """From ``Ka``, ``Kg`` of (1)-(2)."""
        if not Ka > abs(Kg):
            raise DesignError(f"attitude robot: Ka = {Ka} must exceed Kg = {Kg}")
        w0_sq = math.sqrt(Ka * Ka - Kg * Kg)
        return cls(w0_sq=w0_sq, varpi=Kg / w0_sq, Ka=Ka, Kg=Kg)

    @classmethod
    def from_link(cls, l: float, m_t: float, kappa: float, g: float = G_STANDARD) -> "AttitudeRobot":
        """From the link characteristics (paper 1 Table II)."""
        return cls.from_constants(*robot_constants(l, m_t, kappa, g))

    @classmethod
    def from_eq45(cls, w0_sq: float, varpi: float) -> "AttitudeRobot":
        """From the printed constants of (45)/(55); ``Ka``, ``Kg`` are recovered from them."""
        Kg = varpi * w0_sq
        return cls(w0_sq=w0_sq, varpi=varpi, Ka=math.hypot(w0_sq, Kg), Kg=Kg)

    def omega2(self, phi20: float = 0.0) -> float:
        """``omega^2(phi20*)`` (45) [1/s^2]."""
        return omega2_from_constants(phi20, self.w0_sq, self.varpi)


#: Paper 1 Table II (l = 0.505 m, m_t = 0.01 kg, kappa = 0.5686 N m, g = 9.81).
PAPER1_TABLE2: AttitudeRobot = AttitudeRobot.from_link(0.505, 0.01, 0.5686)
#: Paper 1 (55) as printed: omega^2 = 222.6 (sqrt(1 + (0.0873 sin)^2) - 0.0873 sin).
PAPER1_EQ55: AttitudeRobot = AttitudeRobot.from_eq45(222.6, 0.0873)
