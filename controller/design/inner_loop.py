"""Inner motor loop: algebraic pole placement of the 2-DOF PID structure (paper 1 (7)-(8), Fig. 2;
paper 2 (25)-(29), Fig. 3).

Structure
---------
With coupling-torque compensation the fictitious voltage ``q' = q - Gamma_coup / gain`` drives the
motor as (paper 1 (7); paper 2 (27) referred to the link side)::

    theta / q' = G(s) = gain / (s (J s + v)),        gain = n K_m  [N m / V, link side]

and the control law of Fig. 2 is ``q' = R1(s) (u_hat - theta) - R2(s) theta`` with
``R1 = N1 / (s (s + h))``, ``R2 = N2 / (s (s + h))``, ``N1 = a2 s^2 + a1 s + a0``,
``N2 = b2 s^2 + b1 s + b0``. The closed loop is::

    theta / u_hat = gain N1 / (s^2 (s + h) (J s + v) + gain (N1 + N2)).

Placing the four poles at ``p`` means ``s^2 (s+h)(J s+v) + gain (N1+N2) = J (s - p)^4``; placing the
two zeros at ``p`` too means ``N1 = (J / gain) p^2 (s - p)^2``, which cancels two poles and leaves
``M(s) = p^2 / (s - p)^2 = 1 / (1 + eps s)^2`` with ``eps = -1/p`` (paper 1 (8), paper 2 (29)).
Matching the coefficients of ``s^3 .. s^0``::

    h  = -4 p - v / J
    a2 = J p^2 / gain,   a1 = -2 J p^3 / gain,   a0 = J p^4 / gain
    b2 = (6 J p^2 - v h) / gain - a2,   b1 = -4 J p^3 / gain - a1,   b0 = J p^4 / gain - a0 = 0

Reproduction of the published numbers (checked in ``tests/controller/test_design_inner_loop.py``):

* paper 1, motor 1 (J = 6.2e-3, v = 30.4e-3, gain = 100 * 0.003, p = -60): h = 235.1,
  a = (74.4, 8928, 2.678e5), b = (348.2, 8928, 0) vs the published R_{1,1}, R_{2,1}
  (74.2, 8900, 2.67e5), (347, 8900, 0): within 0.4 %.
* paper 1, motor 2: the published R_{1,2}, R_{2,2} (h = 224.6, a2 = 22.2, b2 = 89.7) are reproduced
  within 0.2 % with J2 = 1.85e-3, the value that the published h = 224.6 implies
  (h = 240 - v/J); Table I's rounded J2 = 1.8e-3 gives b2 = 86.7 (3.3 % off). The published
  ``a0 = 79.9 x 10^4`` is a typo for 7.99e4 (= J p^4 / gain).
* paper 2, Table 4 (J = 6.18e-3, v = 3.04e-2): reproduced with gain = 0.3 (= 100 x 0.003, as in
  paper 1). Paper 2's Table 2 lists K^ = 0.21 N m/V, which with n = 100 would give gain = 21 and
  coefficients 70 times smaller than Table 4: Table 2's K^ is inconsistent with Table 4.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import control
import numpy as np

from controller.errors import DesignError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class InnerLoopDesign:
    """Result of `design_inner_loop`: the two PIDs with low-pass term of the inner motor loop.

    Attributes
    ----------
    a2, a1, a0 : float
        Numerator ``N1(s) = a2 s^2 + a1 s + a0`` of ``R1(s)`` (acts on ``u_hat - theta``) [V/rad].
    b2, b1, b0 : float
        Numerator ``N2(s) = b2 s^2 + b1 s + b0`` of ``R2(s)`` (acts on ``-theta``) [V/rad].
    h : float
        Both denominators are ``s (s + h)`` [rad/s].
    eps : float
        Time constant of ``M(s) = 1 / (1 + eps s)^2``, ``eps = -1/p`` [s].
    gain : float
        Link-side torque per volt ``n K_m`` [N m / V].
    J : float
        Motor inertia (link side) [kg m^2].
    v : float
        Viscous friction coefficient (link side) [N m s / rad].
    p : float
        The placed pole [rad/s] (negative).
    """

    a2: float
    a1: float
    a0: float
    b2: float
    b1: float
    b0: float
    h: float
    eps: float
    gain: float
    J: float
    v: float
    p: float

    def r1(self) -> control.TransferFunction:
        """``R1(s) = (a2 s^2 + a1 s + a0) / (s (s + h))``, from ``u_hat - theta`` to ``q'``."""
        return control.tf([self.a2, self.a1, self.a0], [1.0, self.h, 0.0])

    def r2(self) -> control.TransferFunction:
        """``R2(s) = (b2 s^2 + b1 s + b0) / (s (s + h))``, from ``-theta`` to ``q'``."""
        return control.tf([self.b2, self.b1, self.b0], [1.0, self.h, 0.0])

    def plant(self) -> control.TransferFunction:
        """Compensated motor ``theta / q' = gain / (s (J s + v))`` (paper 1 (7))."""
        return control.tf([self.gain], [self.J, self.v, 0.0])

    def closed_loop(self) -> control.TransferFunction:
        """``theta / u_hat`` computed from the plant and the PIDs (not assumed): ``1/(1+eps s)^2``.

        Returns
        -------
        control.TransferFunction
            ``gain N1 / (s^2 (s+h)(J s+v) + gain (N1+N2))`` with the common factor ``(s - p)^2``
            cancelled, i.e. ``p^2 / (s - p)^2``.
        """
        n1 = np.array([self.a2, self.a1, self.a0])
        n2 = np.array([self.b2, self.b1, self.b0])
        num = self.gain * n1
        den = np.polymul(np.polymul([1.0, 0.0, 0.0], [1.0, self.h]), [self.J, self.v])
        den = np.polyadd(den, self.gain * (n1 + n2))
        # cancel the common factor (s - p)^2 placed by design, checking that it is really common
        factor = np.poly([self.p, self.p])
        q_num, r_num = np.polydiv(num, factor)
        q_den, r_den = np.polydiv(den, factor)
        if np.max(np.abs(r_num)) > 1e-9 * np.max(np.abs(num)) or \
                np.max(np.abs(r_den)) > 1e-9 * np.max(np.abs(den)):
            # not a design of this module (edited numbers): return the uncancelled closed loop
            return control.tf(num, den)
        return control.tf(q_num / q_den[0], q_den / q_den[0])

    def as_dict(self) -> dict[str, float]:
        """The parameters as a plain dictionary (for JSON output)."""
        return {k: float(getattr(self, k)) for k in
                ("a2", "a1", "a0", "b2", "b1", "b0", "h", "eps", "gain", "J", "v", "p")}


def design_inner_loop(J: float, v: float, gain: float, p: float = -60.0) -> InnerLoopDesign:
    """Place the four closed-loop poles and the two zeros of the inner loop at ``p``.

    Parameters
    ----------
    J : float
        Motor inertia referred to the link side [kg m^2] (paper 1 Table I: 6.2e-3, 1.8e-3).
    v : float
        Viscous friction referred to the link side [N m s / rad] (30.4e-3, 28.5e-3).
    gain : float
        Torque per volt at the link side ``n K_m`` [N m / V] (100 * 0.003 = 0.3).
    p : float, optional
        Pole location [rad/s], negative; default -60 (``eps = 1/60``).

    Returns
    -------
    InnerLoopDesign

    Raises
    ------
    DesignError
        If a parameter is not positive, ``p`` is not negative, or the design needs ``h <= 0``
        (a pole ``|p| <= v/(4 J)`` slower than the motor's own pole: choose a faster ``p``).
    """
    for name, value in (("J", J), ("v", v), ("gain", gain)):
        if not (math.isfinite(value) and value > 0.0):
            raise DesignError(f"inner loop: {name} = {value!r} must be a positive finite number")
    if not (math.isfinite(p) and p < 0.0):
        raise DesignError(f"inner loop: pole p = {p!r} must be negative (e.g. p = -60 for eps = 1/60)")
    h = -4.0 * p - v / J
    if h <= 0.0:
        raise DesignError(
            f"inner loop: pole p = {p} gives h = {h:.4g} <= 0 (needs |p| > v/(4 J) = {v / (4 * J):.4g}); "
            "choose a faster pole")
    a2 = J * p**2 / gain
    a1 = -2.0 * J * p**3 / gain
    a0 = J * p**4 / gain
    b2 = (6.0 * J * p**2 - v * h) / gain - a2
    b1 = -4.0 * J * p**3 / gain - a1
    b0 = J * p**4 / gain - a0
    design = InnerLoopDesign(a2=a2, a1=a1, a0=a0, b2=b2, b1=b1, b0=b0, h=h, eps=-1.0 / p,
                             gain=gain, J=J, v=v, p=p)
    logger.debug("inner loop designed: %s", design)
    return design
