"""The controller's model of the 2-DOF link (paper 1, (2), (3), (9)-(11), (14)-(15)).

Scalar functions on plain floats (``math``), cheap enough to be called every sample.

Angles: ``theta1, theta2`` joint (motor, link side) azimuth/attitude, ``phi1, phi2`` tip azimuth and
attitude; the fictitious input ``mu`` of (3) is what the link dynamics is affine in.
"""

from __future__ import annotations

import math

from controller.errors import ControllerError

__all__ = [
    "KinematicsError",
    "mu",
    "mu_inverse",
    "link_drift",
    "tip_estimate",
    "theta_star",
]


class KinematicsError(ControllerError, ValueError):
    """The inverse (10) of the fictitious input does not exist (outside the reachable set)."""


def mu(theta1: float, theta2: float, phi1: float, phi2: float) -> tuple[float, float]:
    """Fictitious input (3): ``mu(theta, phi)``.

    Returns
    -------
    (mu1, mu2) : tuple of float
    """
    c_th2 = math.cos(theta2)
    d = theta1 - phi1
    return (
        math.sin(d) * c_th2 / math.cos(phi2),
        math.cos(phi2) * math.sin(theta2) - math.cos(d) * math.sin(phi2) * c_th2,
    )


def mu_inverse(mu1: float, mu2: float, phi1: float, phi2: float) -> tuple[float, float]:
    """Joint angles that produce the fictitious input ``mu`` at tip angles ``phi`` (paper 1, (10)).

    ``theta2 = asin(cos(phi2) mu2 + sin(phi2) sqrt(1 - (mu1 cos(phi2))^2 - mu2^2))`` and
    ``theta1 = phi1 + asin(mu1 cos(phi2) / cos(theta2))``.

    Branch: (10) prints ``+-`` in front of the square root; we take ``+``, the branch that returns
    ``theta`` near ``phi`` (for ``mu1 = 0`` it gives ``theta2 = phi2 + asin(mu2)``, i.e. a deflection
    ``theta2 - phi2`` in (-pi/2, pi/2); the other root is the mirrored configuration of the link bent
    past its base). (10) as printed also lost the ``asin`` of the second line: from (3),
    ``sin(theta1 - phi1) = mu1 cos(phi2) / cos(theta2)``, so ``theta1 = phi1 + asin(...)``.

    Raises
    ------
    KinematicsError
        If ``1 - (mu1 cos(phi2))^2 - mu2^2 < 0`` or the azimuth argument leaves [-1, 1]: no joint
        configuration produces this ``mu``.
    """
    c2 = math.cos(phi2)
    disc = 1.0 - (mu1 * c2) ** 2 - mu2 * mu2
    if disc < 0.0:
        raise KinematicsError(
            f"mu^-1 (paper 1 (10)) has no real solution: 1 - (mu1 cos phi2)^2 - mu2^2 = {disc:.6g} < 0 "
            f"for mu = ({mu1:.6g}, {mu2:.6g}), phi2 = {phi2:.6g} rad; the commanded link deflection is "
            "not reachable -- slow the trajectory down or lower the outer-loop gains"
        )
    s_th2 = c2 * mu2 + math.sin(phi2) * math.sqrt(disc)
    theta2 = math.asin(1.0 if s_th2 > 1.0 else (-1.0 if s_th2 < -1.0 else s_th2))
    arg = mu1 * c2 / math.cos(theta2)
    if arg > 1.0 or arg < -1.0:
        raise KinematicsError(
            f"mu^-1 (paper 1 (10)) azimuth argument mu1 cos(phi2)/cos(theta2) = {arg:.6g} is outside "
            f"[-1, 1] (mu1 = {mu1:.6g}, phi2 = {phi2:.6g}, theta2 = {theta2:.6g} rad)"
        )
    return phi1 + math.asin(arg), theta2


def link_drift(Kg: float, phi2: float, dphi1: float, dphi2: float) -> tuple[float, float]:
    """Drift term ``P(x_hat)`` of the link dynamics (2) (Coriolis/centrifugal and gravity)."""
    s2 = math.sin(phi2)
    c2 = math.cos(phi2)
    return 2.0 * (s2 / c2) * dphi1 * dphi2, -Kg * c2 - s2 * c2 * dphi1 * dphi1


def tip_estimate(
    theta1: float, theta2: float, gamma1: float, gamma2: float, kappa: float
) -> tuple[float, float]:
    """Tip-angle estimator (11) from the joint angles and the measured coupling torques.

    ``phi1 ~ theta1 - Gamma1 / (kappa cos theta2)``, ``phi2 ~ theta2 - Gamma2 / kappa``, as
    published. The attitude is first-order exact in the deflection. The azimuth is first-order exact
    on the horizontal only: by (5) ``Gamma1 ~ kappa (theta1 - phi1) cos(theta2) cos(phi2)``, so away
    from ``phi2 = 0`` the estimated azimuth deflection is ``cos(phi2)`` times the true one (7.6 % low
    at ``phi2 = pi/8``). The paper accepts this ("in the most relevant region of the workspace");
    at rest the azimuth torque vanishes, so it does not bias the final position.
    """
    return theta1 - gamma1 / (kappa * math.cos(theta2)), theta2 - gamma2 / kappa


def theta_star(
    Ka: float,
    Kg: float,
    phi1: float,
    phi2: float,
    dphi1: float,
    dphi2: float,
    ddphi1: float,
    ddphi2: float,
) -> tuple[float, float]:
    """Joint-angle reference (15) of a tip reference ``(phi*, dphi*, ddphi*)``.

    ``theta* = mu^-1(Ka^-1 (ddphi* - P(x_hat*)), phi*)``.
    """
    p1, p2 = link_drift(Kg, phi2, dphi1, dphi2)
    return mu_inverse((ddphi1 - p1) / Ka, (ddphi2 - p2) / Ka, phi1, phi2)
