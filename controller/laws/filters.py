"""Discrete building blocks of the control laws: allocation-free per-sample updates.

* `TustinFilter` -- a low-order SISO transfer function discretised by the bilinear (Tustin)
  transform (optionally pre-warped), run as a transposed direct form II on plain floats.
* `StateSpaceChannels` -- one discrete state-space system (A, B, C, D) applied to several
  independent channels at once (the same controller C'(s) on both axes of the 2-DOF robot).
* `InnerLoopPid` -- the inner position loop of paper 1 Fig. 2 / paper 2 Fig. 3 with coupling-torque
  compensation, saturation and anti-windup.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np
from scipy import signal

from controller.errors import ControllerError

__all__ = [
    "FilterDesignError",
    "InnerLoopCoefficients",
    "InnerLoopPid",
    "StateSpaceChannels",
    "TustinFilter",
    "tustin",
]


class FilterDesignError(ControllerError, ValueError):
    """A filter or controller cannot be discretised or realised as given."""


def tustin(
    num: Sequence[float], den: Sequence[float], sample_time: float, prewarp: float | None = None
) -> tuple[list[float], list[float]]:
    """Bilinear (Tustin) discretisation of ``num(s)/den(s)``, optionally pre-warped at ``prewarp``.

    Returns the z-domain numerator and denominator (highest power first, ``den[0] == 1``), both of
    length ``order + 1``.
    """
    if sample_time <= 0.0:
        raise FilterDesignError(f"sample_time = {sample_time!r} s, it must be > 0")
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if den.size == 0 or num.size > den.size:
        raise FilterDesignError(
            f"transfer function {num.tolist()}/{den.tolist()} is improper; add a filter pole"
        )
    fs = 1.0 / sample_time
    if prewarp is not None:
        fs = prewarp / (2.0 * math.tan(prewarp * sample_time / 2.0))
    bz, az = signal.bilinear(num, den, fs)
    n = az.size
    bz = np.concatenate([np.zeros(n - bz.size), bz])
    return (bz / az[0]).tolist(), (az / az[0]).tolist()


class TustinFilter:
    """SISO ``num(s)/den(s)`` discretised by Tustin, updated per sample without allocation.

    Parameters
    ----------
    num, den : sequence of float
        Continuous-time coefficients, highest power of ``s`` first (proper: ``len(num) <= len(den)``).
    sample_time : float
        Ts [s].
    prewarp : float, optional
        Frequency [rad/s] at which the discrete response matches the continuous one exactly.
    """

    def __init__(
        self,
        num: Sequence[float],
        den: Sequence[float],
        sample_time: float,
        prewarp: float | None = None,
    ) -> None:
        bz, az = tustin(num, den, sample_time, prewarp)
        self.b: list[float] = bz
        self.a: list[float] = az
        self.order: int = len(az) - 1
        self.dc_gain: float = sum(bz) / sum(az) if abs(sum(az)) > 1e-300 else math.inf
        self._z: list[float] = [0.0] * self.order
        self._primed = False

    def reset(self) -> None:
        """Zero the state; the next `step` primes it with its input."""
        for i in range(self.order):
            self._z[i] = 0.0
        self._primed = False

    def prime(self, x0: float) -> None:
        """Set the state to the steady state of a constant input ``x0`` (no start-up transient)."""
        if not math.isfinite(self.dc_gain):
            for i in range(self.order):
                self._z[i] = 0.0
        else:
            y0 = self.dc_gain * x0
            b, a, z = self.b, self.a, self._z
            acc = 0.0
            for i in range(self.order, 0, -1):
                acc += b[i] * x0 - a[i] * y0
                z[i - 1] = acc
        self._primed = True

    def step(self, x: float) -> float:
        """Filter one sample (the first sample after construction/reset primes the state)."""
        if not self._primed:
            self.prime(x)
        b, a, z = self.b, self.a, self._z
        y = b[0] * x + (z[0] if self.order else 0.0)
        n = self.order
        for i in range(n - 1):
            z[i] = z[i + 1] + b[i + 1] * x - a[i + 1] * y
        if n:
            z[n - 1] = b[n] * x - a[n] * y
        return y


class StateSpaceChannels:
    """A discrete state-space system ``x+ = A x + B e, y = C x + D e`` run on ``channels`` inputs.

    All channels share (A, B, C, D) (SISO). Per sample, one matrix product of the stacked system
    ``[x+; y] = [[A, B], [C, D]] [x; e]`` updates every channel at once (two state buffers are
    swapped, so nothing is allocated).
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, channels: int) -> None:
        A = np.atleast_2d(np.asarray(A, dtype=float))
        n = A.shape[0] if A.size else 0
        B = np.asarray(B, dtype=float).reshape(n, -1) if n else np.zeros((0, 1))
        C = np.asarray(C, dtype=float).reshape(-1, n) if n else np.zeros((1, 0))
        D = np.asarray(D, dtype=float).reshape(-1)
        if B.shape[1] != 1 or C.shape[0] != 1 or D.size != 1:
            raise FilterDesignError(
                f"StateSpaceChannels needs a SISO realisation; got B {B.shape}, C {C.shape}, D {D.shape}"
            )
        self.n = n
        self.channels = channels
        self.M = np.zeros((n + 1, n + 1))
        self.M[:n, :n] = A
        self.M[:n, n] = B[:, 0]
        self.M[n, :n] = C[0]
        self.M[n, n] = D[0]
        self._cur = np.zeros((n + 1, channels))
        self._nxt = np.zeros((n + 1, channels))

    @property
    def A(self) -> np.ndarray:
        """State matrix (a view into the stacked matrix)."""
        return self.M[: self.n, : self.n]

    @property
    def B(self) -> np.ndarray:
        """Input matrix, shape (n, 1) (a view)."""
        return self.M[: self.n, self.n :]

    @property
    def C(self) -> np.ndarray:
        """Output matrix, shape (1, n) (a view)."""
        return self.M[self.n :, : self.n]

    @property
    def D(self) -> float:
        """Feedthrough."""
        return float(self.M[self.n, self.n])

    @property
    def x(self) -> np.ndarray:
        """Current state, shape (n, channels) (a view)."""
        return self._cur[: self.n]

    def adopt(self, other: "StateSpaceChannels") -> None:
        """Take the matrices of ``other`` (same order), keeping the state (retuning, no allocation)."""
        if other.n != self.n:
            raise FilterDesignError(
                f"retuned controller has order {other.n}, the running one {self.n}; cannot keep state"
            )
        self.M[...] = other.M

    def reset(self) -> None:
        """Zero the state."""
        self._cur.fill(0.0)
        self._nxt.fill(0.0)

    def step(self, e: np.ndarray, y: np.ndarray) -> None:
        """One sample: ``y = C x + D e`` then ``x <- A x + B e`` (``e``, ``y`` shape (channels,))."""
        cur = self._cur
        cur[self.n] = e
        np.dot(self.M, cur, out=self._nxt)
        y[:] = self._nxt[self.n]
        self._cur, self._nxt = self._nxt, cur

    def step2(self, e0: float, e1: float) -> tuple[float, float]:
        """Two-channel `step` on plain floats (the 2-DOF law's hot path)."""
        cur = self._cur
        n = self.n
        cur[n, 0] = e0
        cur[n, 1] = e1
        nxt = self._nxt
        np.dot(self.M, cur, out=nxt)
        self._cur = nxt
        self._nxt = cur
        return float(nxt[n, 0]), float(nxt[n, 1])


class InnerLoopCoefficients(Protocol):
    """What `InnerLoopPid` reads from a `controller.design.inner_loop.InnerLoopDesign`."""

    a2: float
    a1: float
    a0: float
    b2: float
    b1: float
    b0: float
    h: float
    gain: float


class InnerLoopPid:
    """Inner motor position loop with coupling-torque compensation (paper 1 Fig. 2, paper 2 Fig. 3).

    ``q' = R1(s) (u_hat - theta) - R2(s) theta`` with ``R1 = (a2 s^2 + a1 s + a0)/(s (s + h))`` and
    ``R2 = (b2 s^2 + b1 s + b0)/(s (s + h))``; the amplifier command is
    ``q = q' + Gamma_meas / gain`` (coupling-torque compensation with the *measured* torque, paper 1
    after (6), paper 2 (25)), saturated at ``+-V_s``.

    Discretisation: both PIDs are split into partial fractions,
    ``R(s) = c2 + c_i / s + c_l / (s + h)`` with ``c_i = c0 / h`` and ``c_l = c1 - c2 h - c0 / h``,
    and each part is discretised by Tustin (trapezoidal integrator, bilinear first-order lag). The
    integrator is shared by R1 and R2 (its input is ``c_i1 e - c_i2 theta``).

    Anti-windup: conditional integration -- while the command is saturated, the integrator is frozen
    whenever its input would drive the command further into saturation.

    Friction remedy (paper 1 Sec. VI-G, `controller.design.friction_cycle`): ``dead_zone`` > 0 passes
    the error through a static dead zone ``DZ(e) = e - dead_zone sign(e)`` (0 inside) ahead of the
    integral action only (the proportional and derivative parts keep the raw error), and
    ``gain_scale`` multiplies every coefficient of ``R1`` and ``R2``. The defaults (0, 1) run the
    original PIDs bit for bit.
    """

    def __init__(self, design: InnerLoopCoefficients, sample_time: float, V_s: float, *,
                 dead_zone: float = 0.0, gain_scale: float = 1.0) -> None:
        if V_s <= 0.0:
            raise FilterDesignError(f"saturation V_s = {V_s!r} V, it must be > 0")
        if not (dead_zone >= 0.0 and math.isfinite(dead_zone)):
            raise FilterDesignError(f"dead_zone = {dead_zone!r} rad, it must be >= 0")
        if not (gain_scale > 0.0 and math.isfinite(gain_scale)):
            raise FilterDesignError(f"gain_scale = {gain_scale!r}, it must be > 0")
        h = float(design.h)
        if h <= 0.0:
            raise FilterDesignError(f"inner-loop filter pole h = {h!r}, it must be > 0 (R(s) = N/(s(s+h)))")
        self.sample_time = float(sample_time)
        self.V_s = float(V_s)
        self.gain = float(design.gain)
        self._p1 = float(design.a2)
        self._p2 = float(design.b2)
        self._i1 = float(design.a0) / h
        self._i2 = float(design.b0) / h
        self._l1 = float(design.a1) - float(design.a2) * h - float(design.a0) / h
        self._l2 = float(design.b1) - float(design.b2) * h - float(design.b0) / h
        self.dead_zone = float(dead_zone)
        self.gain_scale = float(gain_scale)
        if gain_scale != 1.0:
            k = self.gain_scale
            self._p1, self._p2, self._i1, self._i2, self._l1, self._l2 = (
                k * self._p1, k * self._p2, k * self._i1, k * self._i2, k * self._l1, k * self._l2)
        half = 0.5 * self.sample_time
        self._alpha = (1.0 - h * half) / (1.0 + h * half)
        self._beta = half / (1.0 + h * half)
        self._half = half
        self.reset()

    def reset(self) -> None:
        """Zero the integrator and lag states."""
        self._integ = 0.0
        self._u_int_prev = 0.0
        self._lag = 0.0
        self._u_lag_prev = 0.0
        self._first = True
        self.saturated = False
        self.q_unsat = 0.0

    def step(self, u_hat: float, theta: float, gamma_meas: float) -> float:
        """Amplifier command [V] for reference ``u_hat``, measured ``theta`` and coupling torque."""
        e = u_hat - theta
        dz = self.dead_zone
        if dz > 0.0:
            ed = e - dz if e > dz else (e + dz if e < -dz else 0.0)
            u_int = self._i1 * ed - self._i2 * theta
        else:
            u_int = self._i1 * e - self._i2 * theta
        u_lag = self._l1 * e - self._l2 * theta
        if self._first:
            # Bumpless start: the controller states are those of a plant that has been at rest at
            # ``theta`` on its reference (e = 0) with q' = 0 (gravity and coupling are held by the
            # coupling-torque compensation); the first sample then sees the actual error.
            u_int0 = -self._i2 * theta
            u_lag0 = -self._l2 * theta
            self._u_int_prev = u_int0
            self._u_lag_prev = u_lag0
            self._lag = u_lag0 * (2.0 * self._beta / (1.0 - self._alpha))
            self._integ = self._p2 * theta - self._lag
            self._first = False
        integ = self._integ + self._half * (u_int + self._u_int_prev)
        lag = self._alpha * self._lag + self._beta * (u_lag + self._u_lag_prev)
        comp = gamma_meas / self.gain
        q = self._p1 * e - self._p2 * theta + integ + lag + comp
        self.q_unsat = q
        vs = self.V_s
        if q > vs or q < -vs:
            self.saturated = True
            if (q > 0.0) == (u_int > 0.0) and u_int != 0.0:
                q -= integ - self._integ
                integ = self._integ
            q = vs if q > vs else (-vs if q < -vs else q)
        else:
            self.saturated = False
        self._integ = integ
        self._u_int_prev = u_int
        self._lag = lag
        self._u_lag_prev = u_lag
        return q
