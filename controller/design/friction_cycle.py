"""The friction limit cycle of the inner motor loops and its dead-zone remedy (paper 1 Sec. VI-G).

Paper 1 Sec. VI-G: "small errors in the positioning of the motors caused by high Coulomb frictions
still remain. These errors are integrated by the integral term of the PID controllers and produce a
periodic signal similar to a sawtooth wave [...] It can be reduced by passing the error signal through
a static block with a dead zone and lowering the motor controller gains. A methodology with which to
design them will be studied in the future." This module is that methodology.

The cycle (what the simulation shows)
-------------------------------------
A motor held by Coulomb friction does not move while the PID's command ``q'`` (coupling torque
compensated) stays inside the breakaway band ``|q'| < b = Gamma_nlc / (n K_m)`` (Table I: 0.48 V
and 0.42 V). The encoder reads the stuck motor with a quantum ``Q`` (2 pi / (2000 x 100) rad), so the
measured error ``E = u_hat - theta_meas`` the PID sees is a fraction of a count that the stuck motor
cannot remove. The integral term ramps ``q'`` at ``K_I E`` until it reaches the band's edge; the
motor slips until the reading changes by one count, ``E`` changes sign, and the ramp reverses: a
triangle ("sawtooth") of amplitude ``b`` in ``q'``, with a period of tens of seconds, each slip a small
kick to the undamped link.

Describing function
-------------------
On the time scale of the cycle (much slower than the inner loop's poles at ``p``) the loop is the PID's
integrator ``k K_I`` (trapezoidal at Ts, a zero-order hold of Ts/2 delay) closed through a relay with
hysteresis: friction gives the hysteresis ``+-b_eff`` on the integrator output (``b`` less the
proportional part's share ``k P_E d`` at the switching instant), quantisation the relay's level: the
measured error toggles between ``+d`` and ``-d`` with ``d = g Q / 2`` (a reference at the middle of a
count; ``g`` the slow-loop gain from the motor angle to ``E``: 1 for motor control only,
``(omega^2 + C'(0)) / Ka`` with the outer loop). With ``N(A) = (4 d_eff / (pi A)) exp(-j asin(b_eff/A))``
and ``G(jw) = k K_I (Ts/2) (z+1)/(z-1) exp(-j w Ts/2)``, ``z = exp(j w Ts)``, the harmonic balance
``1 + N(A) G(jw) = 0`` gives ``A = b_eff / cos(w Ts/2)`` and

    4 d_eff k K_I (Ts/2) cot(w Ts/2) cos(w Ts/2) = pi b_eff,

i.e. ``w ~ 4 d_eff k K_I / (pi b_eff)`` (period ``pi^2 b / (2 k K_I d)``; the exact triangle's period is
``4 b / (k K_I d)``: the describing function is 23 % long on a symmetric cycle).

Remedy
------
A dead zone of width ``delta`` on ``E`` ahead of the integral action (`InnerLoopPid`): the integrator
sees ``d_eff = E[DZ_delta(d + n)]`` (``n``: the sensor noise that reaches ``E`` through the outer loop,
Gaussian with standard deviation ``sigma_E``; ``d_eff = DZ_delta(d)`` without noise). Without noise the
cycle vanishes as soon as ``delta >= g Q`` (every level a stuck motor can leave, up to one count); with
noise ``d_eff`` is never exactly 0 and ``delta = g Q + z sigma_E`` (``z = 3``: 99.7 % of the noise
samples inside the dead zone) stretches the predicted period by ``1/erfc(z/sqrt 2)`` = 370. The gain scale
``k`` lowers every PID gain: the proportional and derivative parts put the noise ``sigma_E`` on the
command (``sigma_q``); ``k`` is the largest value, at most 1, for which ``z k sigma_q`` stays within half
the breakaway band (so noise alone cannot break the motor loose while the frozen integrator holds up
to half of it), and never below twice the lowest gain at which the (conditionally stable) inner loop
is still stable. The price is a static positioning error: inside the dead zone nothing integrates, so
the motor may rest up to ``delta / g + Q`` from its reference; the design states that bound and flags
a design that exceeds the limit it is given.

Validation: ``tests/controller/test_friction_cycle.py`` runs the FMU plant (motor control only, noise
off, Coulomb friction and the 2000-count encoders on, the reference at the middle of a count) and
checks the amplitude and period of the simulated cycle of both motors against `predict_limit_cycle`,
and that the remedy stops it.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from scipy.optimize import brentq
from scipy.special import erfc

from controller.design.inner_loop import InnerLoopDesign
from controller.errors import DesignError

logger = logging.getLogger(__name__)

__all__ = ["DeadZoneDesign", "LimitCycle", "MotorFriction", "dead_zone_mean", "design_dead_zone",
           "lowest_stable_gain_scale", "predict_limit_cycle", "slow_loop_gains"]

#: z-score of the noise the dead zone must contain (three standard deviations).
NOISE_Z: float = 3.0
#: Design horizon [s]: a predicted cycle slower than this counts as vanished (one hour of holding).
HORIZON_S: float = 3600.0


@dataclass(frozen=True)
class MotorFriction:
    """One motor channel as the describing function sees it.

    Attributes
    ----------
    inner : InnerLoopDesign
        The PIDs of the inner loop (paper 1 (7)-(8)).
    coulomb : float
        Coulomb friction torque ``Gamma_nlc`` at the link side [N m] (Table I: 0.144, 0.126).
    resolution : float
        Encoder quantum at the link side [rad] (``2 pi / (counts_per_rev n)``).
    sample_time : float
        Ts [s].
    slow_gain : float
        ``g = -dE/dtheta`` at low frequency (1: motor control only; ``(omega^2 + C'(0))/Ka`` nested).
    noise_sigma : float
        Standard deviation of the sensor noise at the inner-loop error ``E`` [rad] (0: noise-free).
    noise_command_sigma : float
        Standard deviation of that noise on the command through the PID's proportional and
        derivative parts, at gain scale 1 [V].
    name : str
        Label (``motor 1``, ``motor 2``).
    """

    inner: InnerLoopDesign
    coulomb: float
    resolution: float
    sample_time: float
    slow_gain: float = 1.0
    noise_sigma: float = 0.0
    noise_command_sigma: float = 0.0
    name: str = "motor"

    def __post_init__(self) -> None:
        for label in ("coulomb", "resolution", "sample_time", "slow_gain"):
            value = getattr(self, label)
            if not (math.isfinite(value) and value > 0.0):
                raise DesignError(f"friction cycle: {label} = {value!r} must be a positive number")
        for label in ("noise_sigma", "noise_command_sigma"):
            value = getattr(self, label)
            if not (math.isfinite(value) and value >= 0.0):
                raise DesignError(f"friction cycle: {label} = {value!r} must be >= 0")

    @property
    def breakaway_V(self) -> float:
        """``b = Gamma_nlc / (n K_m)``: the breakaway band of the compensated command [V]."""
        return self.coulomb / self.inner.gain


def slow_loop_gains(inner: InnerLoopDesign, gain_scale: float = 1.0) -> tuple[float, float]:
    """``(K_I, P_E)``: integral gain [V/(rad s)] and the DC gain of the rest of ``R1`` [V/rad].

    ``R1(s) = a2 + K_I / s + c_l / (s + h)`` with ``K_I = a0 / h`` and ``c_l = a1 - a2 h - a0 / h``
    (`controller.laws.filters.InnerLoopPid`); ``P_E = a2 + c_l / h``. Both scale with ``gain_scale``.
    """
    h = inner.h
    K_I = inner.a0 / h
    c_l = inner.a1 - inner.a2 * h - inner.a0 / h
    return gain_scale * K_I, gain_scale * (inner.a2 + c_l / h)


def dead_zone_mean(level: float, width: float, sigma: float) -> float:
    """``E[DZ_width(level + n)]``, ``n ~ N(0, sigma^2)``: what the integrator sees on average [rad].

    ``DZ_w(x) = x - w sign(x)`` for ``|x| > w``, else 0. Without noise this is ``DZ_w(level)``.
    """
    if width <= 0.0:
        return float(level)
    if sigma <= 0.0:
        return float(math.copysign(max(abs(level) - width, 0.0), level))

    def pos(mu: float) -> float:          # E[(X - width)^+], X ~ N(mu, sigma^2)
        a = (mu - width) / sigma
        return (mu - width) * 0.5 * erfc(-a / math.sqrt(2.0)) + sigma * math.exp(-0.5 * a * a) / math.sqrt(2 * math.pi)

    return float(pos(level) - pos(-level))


@dataclass(frozen=True)
class LimitCycle:
    """Describing-function prediction of the friction limit cycle of one motor.

    Attributes
    ----------
    exists : bool
        Whether the harmonic balance has a solution.
    amplitude_V : float
        First-harmonic amplitude ``A`` of the command sawtooth ``q'`` [V] (NaN if none).
    period_s : float
        Period [s] (inf if none).
    frequency_rad_s : float
    position_amplitude_rad : float
        Half the toggle of the measured motor angle, ``d / g`` [rad].
    level_rad : float
        Relay level ``d`` before the dead zone [rad]; ``level_seen_rad``: after it (``d_eff``).
    level_seen_rad : float
    hysteresis_V : float
        ``b_eff`` [V].
    dead_zone : float
    gain_scale : float
    """

    exists: bool
    amplitude_V: float
    period_s: float
    frequency_rad_s: float
    position_amplitude_rad: float
    level_rad: float
    level_seen_rad: float
    hysteresis_V: float
    dead_zone: float
    gain_scale: float

    def as_dict(self) -> dict[str, Any]:
        """Plain-data form."""
        return asdict(self)


def predict_limit_cycle(m: MotorFriction, dead_zone: float = 0.0, gain_scale: float = 1.0,
                        level: float | None = None) -> LimitCycle:
    """Harmonic balance of the slow loop (integrator + friction/quantisation relay), see the module docstring.

    Parameters
    ----------
    m : MotorFriction
    dead_zone : float, optional
        Width of the dead zone on the error ahead of the integral action [rad].
    gain_scale : float, optional
        Factor on every PID gain.
    level : float, optional
        Relay level ``d`` [rad]; default ``g Q / 2`` (a reference at the middle of a count).

    Returns
    -------
    LimitCycle
    """
    if not (gain_scale > 0.0 and math.isfinite(gain_scale)):
        raise DesignError(f"gain_scale = {gain_scale!r} must be a positive number")
    if not (dead_zone >= 0.0 and math.isfinite(dead_zone)):
        raise DesignError(f"dead_zone = {dead_zone!r} must be >= 0")
    d = 0.5 * m.slow_gain * m.resolution if level is None else float(level)
    K_I, P_E = slow_loop_gains(m.inner, gain_scale)
    d_eff = dead_zone_mean(d, dead_zone, m.noise_sigma)
    b_eff = m.breakaway_V - P_E * d
    ts = m.sample_time
    none = LimitCycle(False, math.nan, math.inf, 0.0, d / m.slow_gain, d, d_eff, b_eff, dead_zone, gain_scale)
    if not (d_eff > 1e-12 * d and b_eff > 0.0 and K_I > 0.0):
        return none
    c = 4.0 * d_eff * K_I * (ts / 2.0) / (math.pi * b_eff)

    def balance(w: float) -> float:
        x = w * ts / 2.0
        return c * math.cos(x) ** 2 / math.sin(x) - 1.0

    hi = math.pi / ts * (1.0 - 1e-9)
    lo = min(1e-12, hi * 1e-12)
    if balance(hi) > 0.0:
        return none
    w = brentq(balance, lo, hi, xtol=1e-15, rtol=1e-12)
    return LimitCycle(True, b_eff / math.cos(w * ts / 2.0), 2.0 * math.pi / w, w, d / m.slow_gain, d, d_eff, b_eff,
                      dead_zone, gain_scale)


def lowest_stable_gain_scale(inner: InnerLoopDesign) -> float:
    """The gain scale below which the inner loop (conditionally stable: two integrators) is unstable.

    Scanned on the closed-loop characteristic polynomial ``s^2 (s + h)(J s + v) + k gain (N1 + N2)``.
    """
    base = np.polymul(np.polymul([1.0, 0.0, 0.0], [1.0, inner.h]), [inner.J, inner.v])
    n = np.array([inner.a2 + inner.b2, inner.a1 + inner.b1, inner.a0 + inner.b0])

    def stable(k: float) -> bool:
        return bool(np.all(np.roots(np.polyadd(base, k * inner.gain * n)).real < 0.0))

    if not stable(1.0):
        raise DesignError("the inner loop is unstable at gain scale 1")
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if stable(mid) else (mid, hi)
    return hi


@dataclass(frozen=True)
class DeadZoneDesign:
    """The remedy of one motor: dead zone, gain scale, what they cost and what the DF predicts.

    Attributes
    ----------
    motor : str
    dead_zone : float
        Width on the inner-loop error [rad].
    gain_scale : float
    static_error_bound : float
        ``dead_zone / g + Q``: how far from its reference the motor may rest [rad].
    static_error_limit : float
        The bound the design was asked to respect [rad].
    meets_limit : bool
    vanishes : bool
        Whether the predicted cycle with the remedy is gone (no harmonic balance, or a period longer
        than `HORIZON_S`) for the worst level ``g Q`` a stuck motor can leave.
    without, with_remedy : LimitCycle
        Predictions at the symmetric level ``g Q / 2``.
    worst_with_remedy : LimitCycle
        Prediction with the remedy at the worst level ``g Q``.
    lowest_stable_gain_scale : float
    noise_sigma, noise_command_sigma : float
        The noise the design assumed (at the error [rad], on the command at k = 1 [V]).
    notes : tuple of str
    """

    motor: str
    dead_zone: float
    gain_scale: float
    static_error_bound: float
    static_error_limit: float
    meets_limit: bool
    vanishes: bool
    without: LimitCycle
    with_remedy: LimitCycle
    worst_with_remedy: LimitCycle
    lowest_stable_gain_scale: float
    noise_sigma: float
    noise_command_sigma: float
    notes: tuple[str, ...] = field(default=())

    def as_dict(self) -> dict[str, Any]:
        """Plain-data form (for ``flexlink design inner-loop --dead-zone auto --json``)."""
        out = asdict(self)
        out["notes"] = list(self.notes)
        return out


def design_dead_zone(m: MotorFriction, *, static_error_limit: float, dead_zone: float | None = None,
                     gain_scale: float | None = None, noise_z: float = NOISE_Z,
                     horizon: float = HORIZON_S) -> DeadZoneDesign:
    """Choose (or evaluate given) dead-zone width and gain scale for one motor (module docstring).

    Parameters
    ----------
    m : MotorFriction
    static_error_limit : float
        The largest static positioning error accepted [rad].
    dead_zone, gain_scale : float, optional
        Fixed values instead of the designed ones.
    noise_z : float, optional
        z-score of the noise the dead zone must contain.
    horizon : float, optional
        A predicted cycle slower than this [s] counts as vanished.

    Returns
    -------
    DeadZoneDesign
    """
    if not (static_error_limit > 0.0 and math.isfinite(static_error_limit)):
        raise DesignError(f"static_error_limit = {static_error_limit!r} must be a positive number [rad]")
    g, q = m.slow_gain, m.resolution
    k_lo = lowest_stable_gain_scale(m.inner)
    notes: list[str] = []
    delta = g * q + noise_z * m.noise_sigma if dead_zone is None else float(dead_zone)
    if gain_scale is None:
        k = 1.0
        if m.noise_command_sigma > 0.0:
            k = min(1.0, m.breakaway_V / (2.0 * noise_z * m.noise_command_sigma))
        if k < 2.0 * k_lo:
            notes.append(f"gain scale {k:.3g} raised to {2.0 * k_lo:.3g}: twice the lowest stable scale "
                         f"({k_lo:.3g}) of the conditionally stable inner loop")
            k = 2.0 * k_lo
    else:
        k = float(gain_scale)
        if k <= k_lo:
            raise DesignError(f"{m.name}: gain_scale = {k:g} is at or below the lowest stable scale {k_lo:.3g} of "
                              "the inner loop (two integrators: it is only conditionally stable)")
    bound = delta / g + q
    without = predict_limit_cycle(m)
    with_remedy = predict_limit_cycle(m, delta, k)
    worst = predict_limit_cycle(m, delta, k, level=g * q)
    vanishes = (not worst.exists) or worst.period_s > horizon
    meets = bound <= static_error_limit
    if not vanishes:
        notes.append(f"the predicted cycle with the remedy is not gone: period {worst.period_s:.3g} s at the worst "
                     f"level (horizon {horizon:g} s)")
    if not meets:
        notes.append(f"static error bound {bound:.3g} rad exceeds the limit {static_error_limit:.3g} rad")
    for note in notes:
        logger.info("%s: %s", m.name, note)
    return DeadZoneDesign(motor=m.name, dead_zone=delta, gain_scale=k, static_error_bound=bound,
                          static_error_limit=float(static_error_limit), meets_limit=meets, vanishes=vanishes,
                          without=without, with_remedy=with_remedy, worst_with_remedy=worst,
                          lowest_stable_gain_scale=k_lo, noise_sigma=m.noise_sigma,
                          noise_command_sigma=m.noise_command_sigma, notes=tuple(notes))


def with_noise(m: MotorFriction, noise_sigma: float, noise_command_sigma: float) -> MotorFriction:
    """``m`` with another noise assumption."""
    return replace(m, noise_sigma=float(noise_sigma), noise_command_sigma=float(noise_command_sigma))
