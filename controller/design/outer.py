"""Outer-loop controllers C'(s) of paper 1 tuned from (phi_m, w_c): the FOC (51) and its comparators.

Loop and sign convention
------------------------
With ``D_c0 = omega^2 I`` (43) the slow closed loop is ``(s^2 + C'(s) + omega^2) Phi = ...`` (48),
i.e. negative feedback around (52)::

    L(s) = C'(s) / ((s^2 + omega^2) (1 + eps s)^2),      1 + L(s) = 0,

and the design condition is ``L(j w_c) = -exp(j phi_m)`` ([26], before (53)). Solving it for the
controller gives the *target* ``T = C'(j w_c) = exp(j phi_m) (w_c^2 - omega^2) (1 + j eps w_c)^2``,
whose phase is ``phi_m + 2 atan(eps w_c)`` when ``w_c > omega`` (crossover above the resonance, the
only stable choice: Fig. 4). Each structure matches ``T`` with its parameters:

* ``foc`` (51) ``K s^alpha / (1 + rho s)^beta``: phase gives (53), magnitude gives (54).
* ``ioc57`` ``K s``: one parameter, matched in magnitude only (``w_c``); ``phi_m`` is what it gets.
* ``ioc58`` ``K s / (1 + rho s)^2``: idem.
* ``ioc59`` ``K s (1 + sigma s) / (1 + rho s)^3``: ``atan(sigma w_c) = arg T + 3 atan(rho w_c) - 90 deg``,
  then ``K`` from the magnitude.
* ``pd65`` ``(Kp + Kv s) / (1 + rho s)^2``: ``Kp + j Kv w_c = T (1 + j rho w_c)^2``. With the paper's
  specifications ``arg`` of that number is 129.5 deg > 90 deg, hence ``Kp < 0 < Kv``: the printed
  ``-129.8 (1 - 0.0606 s)`` is ``Kp = -129.8``, ``Kv = +7.87``, numerator zero at ``+1/0.0606`` (RHP).

Everything is computed; nothing is typed in. With the paper's specifications (phi_m = 70 deg,
w_c = 20 rad/s, eps = 1/60, rho = 0.01, omega^2 = 222.6) this gives alpha = 1.4388, K = 2.753 ((56):
1.44, 2.748), K = 9.856 ((57): 9.81), K = 10.25 ((58): 10.2), K = 6.607 and sigma = 0.06129 ((59): 6.6065,
0.0613), Kp = -130.4 and Kv/|Kp| = 0.0607 ((65): -129.8, 0.0606).

Realisations
------------
``c_prime`` is a proper integer-order transfer function: for the integer controllers the controller
itself (for ``ioc57`` the improper ideal ``K s``: see `OuterDesign.realisable`), for ``foc`` the product
``K s^n / (1 + rho s)^beta * R(s)`` where ``n = floor(alpha)`` and ``R(s)`` approximates
``s^(alpha - n)``: ``"invfreqs"`` (third-order least-squares fit over [1, 300] rad/s as in (66)-(67),
weighted around ``w_c``),
``"oustaloup"`` or ``"refined-oustaloup"`` (band extended one decade each side, 7 zero/pole pairs),
or ``"paper-eq66"`` (the published (66), meaningful for alpha - n = 0.44 only). ``realisation_band``
(default [1, 300] rad/s, (66)) and ``realisation_order`` (the order of ``R(s)``: invfreqs 3, Oustaloup
``2 n + 1`` = 7, refined Oustaloup ``2 n + 3`` = 9, paper-eq66 3 only) select the band and the order.

``OuterDesign.zpk`` keeps ``c_prime`` as zeros, poles and gain, the factors the design builds it from,
so that the discretisation (`controller.fractional.discretise`) never factors a 9th or 11th-order
polynomial.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np

from controller.design.attitude import PAPER1_EQ55, AttitudeRobot
from controller.errors import DesignError
from controller.fractional.approximation import (PAPER1_EQ66, fit_fractional_power, oustaloup_zpk,
                                                 refined_oustaloup_zpk)

logger = logging.getLogger(__name__)

#: Outer-loop controller structures of paper 1 that `design_outer` tunes.
OUTER_NAMES: tuple[str, ...] = ("foc", "ioc57", "ioc58", "ioc59", "pd65")
#: Integer-order realisations of the FOC.
REALISATIONS: tuple[str, ...] = ("invfreqs", "oustaloup", "refined-oustaloup", "paper-eq66")
#: Default order of ``R(s)`` per realisation (invfreqs: (66)'s third order; Oustaloup n = 3).
DEFAULT_ORDERS: dict[str, int] = {"invfreqs": 3, "oustaloup": 7, "refined-oustaloup": 9, "paper-eq66": 3}
#: Default band of interest of the realisation [rad/s] ((66): [1, 300]).
DEFAULT_BAND: tuple[float, float] = (1.0, 300.0)

Zpk = tuple[np.ndarray, np.ndarray, float]


@dataclass(frozen=True)
class OuterDesign:
    """A designed outer-loop controller ``C'(s)`` (paper 1 (46)) and its realisation.

    Attributes
    ----------
    name : str
        One of `OUTER_NAMES`.
    params : dict
        Designed parameters (``K``, ``alpha``, ``rho``, ``beta``, ``sigma``, ``Kp``, ``Kv``).
    w2 : float
        ``omega^2(phi20*)`` [1/s^2]; ``D_c0 = w2 I`` and ``C(s) = C'(s) + w2`` (46).
    c_prime_ideal : callable
        ``s -> C'(s)`` of the ideal (possibly fractional) controller, vectorised over complex arrays.
    c_prime : control.TransferFunction
        Integer-order ``C'(s)`` used for realisation and the Xi test.
    w_c : float
        Specified gain crossover [rad/s].
    phi_m_deg : float
        Specified phase margin [deg] (for ``ioc57``/``ioc58`` not imposed: see ``notes``).
    eps : float
        Inner-loop time constant included in the design (52) [s].
    phi20 : float
        Target attitude used for ``w2`` [rad].
    realisation : str
        How ``c_prime`` was obtained.
    notes : tuple of str
        Caveats of this design (e.g. the improper ideal derivative).
    zpk : tuple
        ``c_prime`` as ``(zeros, poles, gain)``, from the factors it is built of.
    realisation_band : tuple of float
        Band of interest of the FOC realisation [rad/s].
    realisation_order : int
        Order of the integer approximation ``R(s)`` of ``s^(alpha - floor(alpha))`` (0: none).
    """

    name: str
    params: dict[str, float]
    w2: float
    c_prime_ideal: Callable[[Any], Any] = field(repr=False, compare=False)
    c_prime: control.TransferFunction = field(repr=False, compare=False)
    w_c: float = 20.0
    phi_m_deg: float = 70.0
    eps: float = 1.0 / 60.0
    phi20: float = 0.0
    realisation: str = "exact"
    notes: tuple[str, ...] = ()
    zpk: Zpk | None = field(default=None, repr=False, compare=False)
    realisation_band: tuple[float, float] = DEFAULT_BAND
    realisation_order: int = 0

    def c_full(self) -> control.TransferFunction:
        """``C(s) = C'(s) + omega^2(phi20*)`` (46), from ``phi - phi*`` to ``v``."""
        return self.c_prime + self.w2

    def realisable(self, tau: float) -> control.TransferFunction:
        """A proper version of ``c_prime``: improper parts get a dirty derivative ``s/(1 + tau s)``.

        Only ``ioc57`` (``K s``) is improper; for the others ``c_prime`` is returned unchanged.

        Parameters
        ----------
        tau : float
            Filter time constant [s]; should be well below ``eps`` and the sampling period
            considerations of the law (e.g. ``tau = Ts`` or smaller).
        """
        if not tau > 0.0:
            raise DesignError(f"realisable: tau = {tau} must be positive")
        excess = self._excess()
        if excess <= 0:
            return self.c_prime
        return self.c_prime * control.tf([1.0], [tau, 1.0]) ** excess

    def realisable_zpk(self, tau: float) -> Zpk:
        """`realisable` as ``(zeros, poles, gain)``: ``excess`` poles at ``-1/tau`` added to `zpk`."""
        if not tau > 0.0:
            raise DesignError(f"realisable: tau = {tau} must be positive")
        z, p, k = self.zpk if self.zpk is not None else _zpk_of(self.c_prime)
        excess = self._excess()
        if excess <= 0:
            return z, p, k
        return z, np.concatenate([p, np.full(excess, -1.0 / tau, dtype=complex)]), k / tau**excess

    def _excess(self) -> int:
        num = self.c_prime.num[0][0]
        den = self.c_prime.den[0][0]
        return len(np.trim_zeros(num, "f")) - len(np.trim_zeros(den, "f"))

    def summary(self) -> dict[str, Any]:
        """Plain-data summary (for printing and JSON)."""
        return {"name": self.name, "params": dict(self.params), "w2": self.w2, "w_c": self.w_c,
                "phi_m_deg": self.phi_m_deg, "eps": self.eps, "phi20": self.phi20,
                "realisation": self.realisation, "notes": list(self.notes),
                "realisation_band": list(self.realisation_band), "realisation_order": self.realisation_order,
                "c_prime_num": [float(x) for x in self.c_prime.num[0][0]],
                "c_prime_den": [float(x) for x in self.c_prime.den[0][0]]}


def _target(w_c: float, phi_m: float, w2: float, eps: float) -> tuple[float, float]:
    """Magnitude and phase [rad] of ``C'(j w_c)`` required by ``L(j w_c) = -exp(j phi_m)``."""
    mag = (w_c * w_c - w2) * (1.0 + (eps * w_c) ** 2)
    phase = phi_m + 2.0 * math.atan(eps * w_c)
    return mag, phase


def _zpk_of(tf: control.TransferFunction) -> Zpk:
    num = np.trim_zeros(np.asarray(tf.num[0][0], dtype=float), "f")
    den = np.trim_zeros(np.asarray(tf.den[0][0], dtype=float), "f")
    return np.roots(num).astype(complex), np.roots(den).astype(complex), float(num[0] / den[0])


def _tf_of(zpk: Zpk) -> control.TransferFunction:
    z, p, k = zpk
    return control.tf(k * np.real(np.poly(z)) if len(z) else [k], np.real(np.poly(p)) if len(p) else [1.0])


def checked_realisation_order(realisation: str, order: int | None) -> int:
    """The order of ``R(s)`` for ``realisation`` (default `DEFAULT_ORDERS`), checked.

    Raises
    ------
    DesignError
        An order the realisation cannot have (even Oustaloup orders, refined below 3, paper-eq66 not 3).
    """
    if realisation not in REALISATIONS:
        raise DesignError(f"unknown realisation {realisation!r}: choose one of {', '.join(REALISATIONS)}")
    if order is None:
        return DEFAULT_ORDERS[realisation]
    if isinstance(order, bool) or not float(order).is_integer() or int(order) < 1:
        raise DesignError(f"realisation_order = {order!r} must be a positive integer")
    order = int(order)
    if realisation == "oustaloup" and order % 2 == 0:
        raise DesignError(f"realisation_order = {order}: Oustaloup's filter has 2 n + 1 zero/pole pairs (an odd "
                          f"order: {order - 1} or {order + 1})")
    if realisation == "refined-oustaloup" and (order % 2 == 0 or order < 3):
        raise DesignError(f"realisation_order = {order}: the refined Oustaloup filter has order 2 n + 3 (odd, >= 3)")
    if realisation == "paper-eq66" and order != 3:
        raise DesignError(f"realisation_order = {order}: paper-eq66 is the published third-order (66)")
    return order


def _check_realisation_band(band: Any) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in band)
    except (TypeError, ValueError):
        raise DesignError(f"realisation_band = {band!r}: give two frequencies [lo, hi] in rad/s") from None
    if not (0.0 < lo < hi and math.isfinite(hi)):
        raise DesignError(f"realisation_band = [{lo}, {hi}] rad/s must satisfy 0 < lo < hi")
    return lo, hi


def _realise_power(frac: float, realisation: str, band: tuple[float, float], w_c: float,
                   order: int) -> Zpk:
    """Integer-order approximation of ``s^frac`` (``0 <= frac < 1``) as ``(zeros, poles, gain)``."""
    if frac < 1e-12:
        return np.zeros(0, complex), np.zeros(0, complex), 1.0
    lo, hi = band
    if realisation == "invfreqs":
        # weighted around the crossover (peak weight 10): pm error 0.4 deg instead of 1.0 deg unweighted
        return _zpk_of(fit_fractional_power(frac, lo, hi, order, w_c=w_c))
    if realisation == "oustaloup":
        return oustaloup_zpk(frac, lo / 10.0, hi * 10.0, (order - 1) // 2)
    if realisation == "refined-oustaloup":
        return refined_oustaloup_zpk(frac, lo / 10.0, hi * 10.0, (order - 3) // 2)
    if realisation == "paper-eq66":
        if abs(frac - 0.44) > 0.005:
            raise DesignError(f"realisation 'paper-eq66' approximates s^0.44, but this design needs "
                              f"s^{frac:.4f}: use 'invfreqs', 'oustaloup' or 'refined-oustaloup'")
        return _zpk_of(PAPER1_EQ66)
    raise DesignError(f"unknown realisation {realisation!r}: choose one of {', '.join(REALISATIONS)}")


def design_outer(name: str, *, phi_m_deg: float = 70.0, w_c: float = 20.0, eps: float = 1.0 / 60.0,
                 rho: float = 0.01, w2: float | None = None, phi20: float = 0.0,
                 robot: AttitudeRobot | None = None, realisation: str = "invfreqs",
                 realisation_band: tuple[float, float] = DEFAULT_BAND, fit_order: int | None = None,
                 realisation_order: int | None = None) -> OuterDesign:
    """Tune an outer-loop controller of paper 1 for ``L(j w_c) = -exp(j phi_m)`` with (52).

    Parameters
    ----------
    name : str
        ``foc`` (51)/(53)-(54), ``ioc57``, ``ioc58``, ``ioc59`` or ``pd65`` (see module docstring).
    phi_m_deg : float, optional
        Phase margin specification [deg] (not imposed on ``ioc57``/``ioc58``: one parameter only).
    w_c : float, optional
        Gain crossover specification [rad/s]; must exceed ``omega(phi20*)``.
    eps : float, optional
        Inner-loop time constant [s] included in the design; 0 designs on the slow model only.
    rho : float, optional
        Low-pass time constant of the controllers [s] (unused by ``ioc57``).
    w2 : float, optional
        ``omega^2`` [1/s^2]; default ``robot.omega2(phi20)``.
    phi20 : float, optional
        Target attitude [rad] for ``w2``.
    robot : AttitudeRobot, optional
        Default `controller.design.attitude.PAPER1_EQ55` (paper 1 (55)).
    realisation : str, optional
        FOC realisation (`REALISATIONS`); ignored by the integer controllers.
    realisation_band : tuple of float, optional
        Band of interest of the FOC realisation [rad/s] ((66): [1, 300]; the Oustaloup filters are
        spread one decade beyond it on each side).
    fit_order : int, optional
        Former name of ``realisation_order`` (kept for callers of the ``invfreqs`` fit).
    realisation_order : int, optional
        Order of ``R(s)`` (`DEFAULT_ORDERS`; see `checked_realisation_order`).

    Returns
    -------
    OuterDesign

    Raises
    ------
    DesignError
        Unknown name, ``w_c`` not above the resonance, or a ``phi_m`` that the structure cannot reach.
    """
    if name not in OUTER_NAMES:
        raise DesignError(f"unknown outer controller {name!r}: choose one of {', '.join(OUTER_NAMES)}")
    robot = PAPER1_EQ55 if robot is None else robot
    w2 = robot.omega2(phi20) if w2 is None else float(w2)
    if not (w2 > 0 and math.isfinite(w2)):
        raise DesignError(f"omega^2 = {w2} must be positive")
    if not (eps >= 0.0 and rho >= 0.0):
        raise DesignError(f"eps = {eps} and rho = {rho} must be >= 0")
    w_res = math.sqrt(w2)
    if not (math.isfinite(w_c) and w_c > w_res):
        raise DesignError(
            f"{name}: w_c = {w_c} rad/s is not above the resonance omega = {w_res:.3f} rad/s; the loop (52) "
            f"is only stabilised with a crossover above the resonance (Fig. 4): choose w_c > {w_res:.2f}")
    band = _check_realisation_band(realisation_band)
    order_used = 0
    phi_m = math.radians(phi_m_deg)
    mag, phase = _target(w_c, phi_m, w2, eps)
    a_rho = math.atan(rho * w_c)
    notes: list[str] = []
    realisation_used = realisation if name == "foc" else "exact"

    if name == "foc":
        beta = 2.0
        alpha = (phase + beta * a_rho) / (math.pi / 2.0)                   # (53)
        if not 0.0 < alpha < 2.0:
            raise DesignError(
                f"foc: phi_m = {phi_m_deg} deg at w_c = {w_c} rad/s needs alpha = {alpha:.3f}, outside (0, 2) "
                "where the loop is stable (Sec. V-E): lower phi_m or w_c, or reduce rho / eps")
        K = mag * (1.0 + (rho * w_c) ** 2) ** (beta / 2.0) / w_c**alpha   # (54)
        params = {"K": K, "alpha": alpha, "rho": rho, "beta": beta}

        def ideal(s: Any) -> Any:
            s = np.asarray(s, dtype=complex)
            return K * s**alpha / (1.0 + rho * s) ** beta

        n_int = math.floor(alpha)
        order_used = checked_realisation_order(realisation, realisation_order if realisation_order is not None
                                       else fit_order)
        az, ap, ak = _realise_power(alpha - n_int, realisation, band, w_c, order_used)
        if alpha - n_int < 1e-12:
            order_used = 0
        # K s^n / (1 + rho s)^beta = (K / rho^beta) s^n / (s + 1/rho)^beta
        zpk = (np.concatenate([np.zeros(n_int, complex), az]),
               np.concatenate([np.full(int(beta), -1.0 / rho, complex) if rho > 0 else np.zeros(0, complex), ap]),
               float(K / rho**beta * ak) if rho > 0 else float(K * ak))
        c_prime = _tf_of(zpk)
    elif name in ("ioc57", "ioc58"):
        beta = 0.0 if name == "ioc57" else 2.0
        r = 0.0 if name == "ioc57" else rho
        K = mag * (1.0 + (r * w_c) ** 2) ** (beta / 2.0) / w_c
        params = {"K": K} if name == "ioc57" else {"K": K, "rho": rho}
        achieved = math.degrees(math.pi / 2.0 - beta * math.atan(r * w_c) - 2.0 * math.atan(eps * w_c))
        notes.append(f"one parameter: tuned for w_c only; phi_m achieved = {achieved:.2f} deg "
                     f"(specification {phi_m_deg} deg not imposed)")

        def ideal(s: Any) -> Any:
            s = np.asarray(s, dtype=complex)
            return K * s / (1.0 + r * s) ** beta

        if name == "ioc57":
            c_prime = control.tf([K, 0.0], [1.0])
            notes.append("ideal derivative K s is improper: c_prime is the ideal K s; realise it with a "
                         "dirty derivative K s/(1 + tau s), tau << eps (OuterDesign.realisable(tau)), or as "
                         "D_c1 = K (velocity feedback) in Xi (24), which violates the noise condition (41)")
        else:
            c_prime = control.tf([K, 0.0], [rho**2, 2.0 * rho, 1.0])
    elif name == "ioc59":
        beta = 3.0
        lead = phase + beta * a_rho - math.pi / 2.0
        if not 0.0 < lead < math.pi / 2.0:
            raise DesignError(
                f"ioc59: phi_m = {phi_m_deg} deg at w_c = {w_c} rad/s needs a lead of {math.degrees(lead):.1f} deg "
                "from (1 + sigma s), outside (0, 90) deg: choose phi_m between "
                f"{math.degrees(math.pi / 2 - beta * a_rho - 2 * math.atan(eps * w_c)):.1f} and "
                f"{math.degrees(math.pi - beta * a_rho - 2 * math.atan(eps * w_c)):.1f} deg")
        sigma = math.tan(lead) / w_c
        if rho > 0 and sigma <= rho:
            raise DesignError(f"ioc59: sigma = {sigma:.4g} s is not above rho = {rho} s (phase-lead term needs "
                              "sigma > rho): raise phi_m or lower rho")
        K = mag * (1.0 + (rho * w_c) ** 2) ** (beta / 2.0) / (w_c * math.hypot(1.0, sigma * w_c))
        params = {"K": K, "sigma": sigma, "rho": rho, "beta": beta}

        def ideal(s: Any) -> Any:
            s = np.asarray(s, dtype=complex)
            return K * s * (1.0 + sigma * s) / (1.0 + rho * s) ** beta

        c_prime = control.tf([K * sigma, K, 0.0], np.polynomial.polynomial.polypow([1.0, rho], 3)[::-1])
    else:  # pd65
        z = mag * complex(math.cos(phase), math.sin(phase)) * (1.0 + 1j * rho * w_c) ** 2
        Kp, Kv = z.real, z.imag / w_c
        if not Kv > 0.0:
            raise DesignError(
                f"pd65: phi_m = {phi_m_deg} deg at w_c = {w_c} rad/s needs Kv = {Kv:.4g} <= 0 (phase of the target "
                f"{math.degrees(math.atan2(z.imag, z.real)):.1f} deg not in (0, 180)): lower phi_m")
        params = {"Kp": Kp, "Kv": Kv, "rho": rho, "zero_time_constant": Kv / abs(Kp) if Kp else math.inf}
        if Kp < 0:
            notes.append(f"Kp < 0: C'(s) = {Kp:.4g} (1 - {Kv / abs(Kp):.4g} s)/(1 + {rho} s)^2 as printed in (65)")
        notes.append("C'(0) = Kp != 0 violates the offset condition (42): constant sensor offsets leave a "
                     "steady tip error")

        def ideal(s: Any) -> Any:
            s = np.asarray(s, dtype=complex)
            return (Kp + Kv * s) / (1.0 + rho * s) ** 2

        c_prime = control.tf([Kv, Kp], [rho**2, 2.0 * rho, 1.0])

    if name != "foc":
        zpk = _zpk_of(c_prime) if name != "ioc57" else (np.zeros(1, complex), np.zeros(0, complex), float(K))
    design = OuterDesign(name=name, params=params, w2=w2, c_prime_ideal=ideal, c_prime=c_prime, w_c=w_c,
                         phi_m_deg=phi_m_deg, eps=eps, phi20=phi20, realisation=realisation_used, notes=tuple(notes),
                         zpk=zpk, realisation_band=band, realisation_order=order_used)
    logger.debug("designed %s: %s", name, params)
    return design
