"""The high-pass-filter comparator of paper 1 Sec. VI-F: static gains (18), H_hp(s), steady error (63)-(64).

Gains. With the sensor offset removed by a high-pass filter, (39) no longer constrains ``D_c`` and the
static law (18) ``v = lambda_pos (phi - phi*) + lambda_vel (dphi - dphi*)`` is tuned on the feedback-
linearised slow model, a double integrator, without the fast dynamics:
``L(s) = (lambda_pos + lambda_vel s) / s^2`` with ``L(j w_c) = -exp(j phi_m)``, i.e.
``lambda_pos + j lambda_vel w_c = w_c^2 exp(j phi_m)``. For phi_m = 70 deg, w_c = 20 rad/s this gives
``lambda_pos = 136.8`` and ``lambda_vel = 18.79``, the published lambda_{1,2} = 136.8 and
lambda_{3,4} = 18.8 (the paper does not state the rule; this one reproduces both numbers).

Filter. ``H_hp = 1 - H_lp`` with ``H_lp`` a Butterworth low-pass of order 3 and cutoff 0.5 rad/s:
``(s^3 + s^2 + 0.5 s) / (s^3 + s^2 + 0.5 s + 0.125)`` as printed.

Steady error. Eliminating ``theta2*`` between (63) ``lambda_2 (phi2* - theta2*) + Kg cos(theta2*) = 0``
and (64) ``Kg cos(phi2) = Ka sin(theta2* - phi2)`` gives the attitude error of the scheme under
gravity; at the experiments' target ``phi2* = pi/8`` with Table II it is 0.0445 rad in magnitude
(published: 0.0443 rad, 22.37 mm). With (63)-(64) as printed the tip ends *above* the target
(``phi2* - phi2 < 0``); the paper quotes the magnitude.
"""

from __future__ import annotations

import math

import control
import numpy as np
from scipy.optimize import brentq
from scipy.signal import butter

from controller.errors import DesignError


def design_static_gains(phi_m_deg: float = 70.0, w_c: float = 20.0) -> tuple[float, float]:
    """``(lambda_pos, lambda_vel)`` of (18) for ``L = (lambda_pos + lambda_vel s)/s^2`` to meet (phi_m, w_c)."""
    if not (0.0 < phi_m_deg < 90.0):
        raise DesignError(f"static gains: phi_m = {phi_m_deg} deg must be in (0, 90) for positive gains "
                          "(lambda_pos = w_c^2 cos(phi_m))")
    if not w_c > 0.0:
        raise DesignError(f"static gains: w_c = {w_c} must be positive")
    phi = math.radians(phi_m_deg)
    return w_c * w_c * math.cos(phi), w_c * math.sin(phi)


def highpass_filter(order: int = 3, cutoff: float = 0.5) -> control.TransferFunction:
    """``H_hp(s) = 1 - H_lp(s)``, ``H_lp`` the analog Butterworth low-pass of ``order`` and ``cutoff`` [rad/s]."""
    if order < 1 or not cutoff > 0:
        raise DesignError(f"high-pass filter: order = {order} must be >= 1 and cutoff = {cutoff} > 0")
    b, a = butter(order, cutoff, btype="low", analog=True)
    b = np.asarray(b, dtype=float) / a[0]
    a = np.asarray(a, dtype=float) / a[0]
    num = a.copy()
    num[-len(b):] -= b
    return control.tf(num, a)


def hpf_steady_attitude_error(phi2_ref: float, lambda_pos: float, Ka: float, Kg: float) -> float:
    """``phi2* - phi2`` at rest from (63)-(64) [rad] (see the module docstring for the sign)."""
    theta2 = brentq(lambda t: lambda_pos * (phi2_ref - t) + Kg * math.cos(t), phi2_ref - 1.0, phi2_ref + 1.5)
    phi2 = brentq(lambda p: Kg * math.cos(p) - Ka * math.sin(theta2 - p), theta2 - 1.0, theta2 + 0.5)
    return phi2_ref - phi2
