"""Fixed-step explicit Euler for model-exchange FMUs, with state-event localisation.

`EulerIntegrator`
    x(t + h) = x(t) + h x'(t) on the grid t_k = t_start + k h of each communication interval,
    with state-event localisation: when an event indicator changes sign over a step, the Euler
    solution x(t + s) = x(t) + s x'(t) is linear in s, and the first crossing is located on s by a
    safeguarded Illinois (regula falsi) iteration to max(1e-10 s, 1e-12 |t|); the step ends there.
"""

from __future__ import annotations

import logging
import math
from ctypes import POINTER, c_double

import numpy as np

from cosim.errors import SystemDefinitionError
from cosim.instance import CallFailed
from cosim.me_equations import REACHED, ROOT, STEP, ModelEquations, crossed

logger = logging.getLogger(__name__)

_DOUBLE_P = POINTER(c_double)

class EulerIntegrator:
    """Fixed-step explicit Euler with state-event localisation (see the module docstring).

    Parameters
    ----------
    eq : ModelEquations
    t0 : float
    euler_step : float or None
        Step; None: one step per communication interval. Must divide every interval.
    max_steps : int
        Euler steps allowed per communication interval.

    Attributes
    ----------
    t : float
    n_rhs : int
        Derivative evaluations.
    n_root_evals : int
        Event-indicator evaluations of the localisation.
    roots : numpy.ndarray
        After a `ROOT` return: per indicator, +1 / -1 if it crossed zero upwards / downwards.
    """

    def __init__(self, eq: ModelEquations, t0: float, euler_step: float | None = None,
                 max_steps: int = 5000) -> None:
        self.eq = eq
        self.euler_step = euler_step
        self.max_steps = int(max_steps)
        self.n_rhs = 0
        self.n_root_evals = 0
        self.n_steps = 0
        n = max(eq.nx, 1)
        m = max(eq.nz, 1)
        self.x = np.zeros(n)
        self._xt = np.zeros(n)
        self.dx = np.zeros(n)
        self._px = self.x.ctypes.data_as(_DOUBLE_P)
        self._pxt = self._xt.ctypes.data_as(_DOUBLE_P)
        self._pdx = self.dx.ctypes.data_as(_DOUBLE_P)
        self.z = np.zeros(m)[: eq.nz]
        self._zt = np.zeros(m)[: eq.nz]
        self._zprod = np.zeros(m)[: eq.nz]
        self._pz = self.z.ctypes.data_as(_DOUBLE_P)
        self._pzt = self._zt.ctypes.data_as(_DOUBLE_P)
        self.roots = np.zeros(eq.nz, dtype=np.int32)
        self._span = math.nan
        self._n_grid = 1
        self._g0 = self._gend = self._gh = float(t0)
        self._gk = 1
        self.t = float(t0)
        self.reinit(t0)

    def reinit(self, t: float, nominals: bool = True) -> None:
        """Take the FMU's current states and event indicators at ``t``."""
        eq = self.eq
        comp = eq.comp
        if eq.nx:
            st = eq.get_x(comp, self._px, eq.nx)
            if st > 1:
                raise eq.failed("get_x", st)
        if eq.nz:
            st = eq.get_z(comp, self._pz, eq.nz)
            if st > 1:
                raise eq.failed("get_z", st)
        self.t = float(t)

    def indicators(self) -> np.ndarray:
        """The event indicators at `t` (kept from the last step)."""
        return self.z

    def begin_interval(self, t: float, t_end: float) -> int:
        """Lay the Euler grid on [t, t_end]; returns the step budget of the interval.

        Raises
        ------
        SystemDefinitionError
            ``euler_step`` does not divide the interval (to 1e-9 relative), or needs more than
            ``max_steps`` steps.
        """
        span = t_end - t
        if span != self._span:
            if self.euler_step is None:
                n = 1
            else:
                n = int(round(span / self.euler_step))
                if n < 1 or abs(n * self.euler_step - span) > 1e-9 * span:
                    raise SystemDefinitionError(
                        f"instance '{self.eq.instance}': euler_step = {self.euler_step!r} does not divide "
                        f"the communication interval {span!r} s ({span / self.euler_step:.6g} steps); "
                        "choose euler_step = step_size / n"
                    )
                if n > self.max_steps:
                    raise SystemDefinitionError(
                        f"instance '{self.eq.instance}': euler_step = {self.euler_step!r} needs {n} steps "
                        f"per communication interval, more than max_internal_steps = {self.max_steps}"
                    )
            self._span = span
            self._n_grid = n
        self._g0 = t
        self._gend = t_end
        self._gh = span / self._n_grid
        self._gk = 1
        return self._n_grid + self.max_steps

    def step(self, t_stop: float, one_step: bool = True) -> int:
        """One Euler step to the next grid point or to ``t_stop`` (a time event), whichever is first;
        shortened to the first sign change of an event indicator.

        Returns
        -------
        int
            `STEP`, `REACHED` or `ROOT`; the FMU's time and states are set to `t`.
        """
        eq = self.eq
        comp = eq.comp
        t = self.t
        k = self._gk
        n = self._n_grid
        tg = self._gend if k >= n else self._g0 + k * self._gh
        while tg <= t and k < n:
            k += 1
            tg = self._gend if k >= n else self._g0 + k * self._gh
        t1 = tg if tg < t_stop else t_stop
        h = t1 - t
        if eq.nx:
            pdx = self._pdx
            st = eq.get_dx(comp, pdx, eq.nx)
            self.n_rhs += 1
            if st > 1:
                raise eq.failed("get_dx", st)
            if not math.isfinite(sum(pdx[: eq.nx])) and not all(map(math.isfinite, pdx[: eq.nx])):
                raise CallFailed(eq.instance, f"Euler ({eq.names['get_dx']} returned non-finite derivatives "
                                 f"at t = {t!r} s)", 3)
            xt = self._xt
            np.multiply(self.dx, h, out=xt)
            xt += self.x
        st = eq.set_time(comp, t1)
        if st > 1:
            raise eq.failed("set_time", st)
        if eq.nx:
            st = eq.set_x(comp, self._pxt, eq.nx)
            if st > 1:
                raise eq.failed("set_x", st)
        if eq.nz:
            st = eq.get_z(comp, self._pzt, eq.nz)
            if st > 1:
                raise eq.failed("get_z", st)
            np.multiply(self.z, self._zt, out=self._zprod)
            if not self._zprod.min() > 0.0 and crossed(self.z, self._zt).any():
                return self._locate(t, h)
            self.z, self._zt = self._zt, self.z
            self._pz, self._pzt = self._pzt, self._pz
        if eq.nx:
            self.x, self._xt = self._xt, self.x
            self._px, self._pxt = self._pxt, self._px
        self.n_steps += 1
        self.t = t1
        if t1 == tg:
            k += 1
        self._gk = k
        return REACHED if t1 >= t_stop else STEP

    def _evaluate_at(self, t: float, s: float, out: np.ndarray) -> None:
        """Set the FMU to (t + s, x + s dx) and read the indicators into ``out``."""
        eq = self.eq
        comp = eq.comp
        st = eq.set_time(comp, t + s)
        if st > 1:
            raise eq.failed("set_time", st)
        if eq.nx:
            np.multiply(self.dx, s, out=self._xt)
            self._xt += self.x
            st = eq.set_x(comp, self._pxt, eq.nx)
            if st > 1:
                raise eq.failed("set_x", st)
        st = eq.get_z(comp, out.ctypes.data_as(_DOUBLE_P), eq.nz)
        self.n_root_evals += 1
        if st > 1:
            raise eq.failed("get_z", st)

    def _locate(self, t: float, h: float) -> int:
        """The first sign change on (t, t + h]: safeguarded Illinois iteration on s.

        The bracket [lo, hi] keeps "no indicator has changed sign with respect to z(t) at lo" and
        "at least one has at hi"; the secant of the indicator whose estimated crossing is earliest
        gives the next point, nudged at least tol/2 inside the bracket, the retained end's value
        is weighted (Illinois) when the same end is kept twice; it stops when hi - lo <= tol.
        The step ends at hi (just after the crossing, as CVODE's root finding).
        """
        tol = max(1e-10, 1e-12 * abs(t))
        z0 = self.z.copy()
        lo, hi = 0.0, h
        zlo = z0.copy()
        zhi = self._zt.copy()
        zmid = np.empty_like(zhi)
        alpha = 1.0
        side = prev_side = 0
        for _ in range(200):
            if hi - lo <= tol:
                break
            if side and side == prev_side:
                alpha = alpha * 2.0 if side == 2 else alpha * 0.5
            else:
                alpha = 1.0
            prev_side = side
            mask = crossed(z0, zhi)
            num = zhi[mask]
            den = zhi[mask] - alpha * zlo[mask]
            with np.errstate(divide="ignore", invalid="ignore"):
                frac = np.where(den != 0.0, num / den, 0.0)
            frac = np.nan_to_num(np.abs(frac), nan=0.5, posinf=1.0)
            mid = hi - (hi - lo) * float(min(frac.max(), 1.0)) if frac.size else 0.5 * (lo + hi)
            width = hi - lo
            if mid - lo < 0.5 * tol or mid <= lo:
                ratio = width / tol
                mid = lo + (0.1 if ratio > 5.0 else 0.5 / ratio) * width
            if hi - mid < 0.5 * tol or mid >= hi:
                ratio = width / tol
                mid = hi - (0.1 if ratio > 5.0 else 0.5 / ratio) * width
            self._evaluate_at(t, mid, zmid)
            if crossed(z0, zmid).any():
                hi = mid
                zhi[:] = zmid
                side = 1
            else:
                lo = mid
                zlo[:] = zmid
                side = 2
        # end the step at the crossing (just after it)
        comp = self.eq.comp
        st = self.eq.set_time(comp, t + hi)
        if st > 1:
            raise self.eq.failed("set_time", st)
        if self.eq.nx:
            np.multiply(self.dx, hi, out=self._xt)
            self._xt += self.x
            self.x, self._xt = self._xt, self.x
            self._px, self._pxt = self._pxt, self._px
            st = self.eq.set_x(comp, self._px, self.eq.nx)
            if st > 1:
                raise self.eq.failed("set_x", st)
        mask = crossed(z0, zhi)
        self.roots[:] = np.where(mask, np.where(z0 < 0.0, 1, -1), 0)
        self.z[:] = zhi
        self.n_steps += 1
        self.t = t + hi
        return ROOT

    def close(self) -> None:
        """Nothing to free (kept for symmetry with `CVodeIntegrator`)."""


__all__ = ["EulerIntegrator"]
