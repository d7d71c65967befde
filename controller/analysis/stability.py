"""Stability checks of paper 1: the eigenvalues of Xi (24) and a linearised bound on eps.

Xi (24) for the 2-DOF robot with ``C'(s) = diag(C', C')`` realised as ``(A_c, B_c0, C_c)`` (plus a
feed-through ``D'`` when ``C'`` is biproper), ``D_c0 = (omega^2 + D') I`` (40), ``D_c1 = 0`` and
``B_c1 = 0`` (41)::

    Xi = [[0,      I,      0   ],
          [-D_c0, -D_c1,  -C_c ],
          [B_c0,   B_c1,   A_c ]]

The ideal derivative (57) ``K s`` has no state-space form with ``D_c1 = 0``: it is ``D_c1 = K I`` (velocity
feedback) -- allowed by (24), although it breaks the noise condition (41). `xi_matrix` builds it that
way and says so in `XiCheck.notes`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np
from scipy.linalg import block_diag

from controller.errors import AnalysisError


@dataclass(frozen=True)
class XiCheck:
    """Result of `xi_eigenvalues`.

    Attributes
    ----------
    eigenvalues : numpy.ndarray
        Eigenvalues of Xi (complex).
    max_real_part : float
        Largest real part; the theorem of Sec. IV-F needs it < 0.
    stable : bool
        ``max_real_part < 0``.
    order : int
        Controller states per axis ``n / 2``.
    notes : tuple of str
        How the controller was mapped onto (24).
    """

    eigenvalues: np.ndarray
    max_real_part: float
    stable: bool
    order: int
    notes: tuple[str, ...] = ()


def _split(c_prime: control.TransferFunction) -> tuple[float, float, control.TransferFunction, list[str]]:
    """``C' = d1 s + d0 + strictly proper`` (only one degree of improperness is allowed)."""
    num = np.trim_zeros(np.asarray(c_prime.num[0][0], dtype=float), "f")
    den = np.trim_zeros(np.asarray(c_prime.den[0][0], dtype=float), "f")
    notes: list[str] = []
    excess = len(num) - len(den)
    if excess > 1:
        raise AnalysisError(f"Xi: C'(s) has {excess} more zeros than poles; at most a derivative term fits (24)")
    q, r = np.polydiv(num, den) if excess >= 0 else (np.array([0.0]), num)
    q = np.atleast_1d(q)
    d1 = float(q[-2]) if len(q) >= 2 else 0.0
    d0 = float(q[-1]) if len(q) >= 1 else 0.0
    if d1 != 0.0:
        notes.append(f"improper C'(s): derivative part mapped to D_c1 = {d1:.4g} I (violates (41))")
    if d0 != 0.0:
        notes.append(f"biproper C'(s): feed-through {d0:.4g} added to D_c0")
    rest = control.tf(r if np.any(r) else [0.0], den)
    return d1, d0, rest, notes


def xi_matrix(c_prime: control.TransferFunction, w2: float, axes: int = 2) -> tuple[np.ndarray, list[str]]:
    """Build Xi (24) for ``axes`` identical decoupled axes.

    Parameters
    ----------
    c_prime : control.TransferFunction
        Integer-order ``C'(s)`` (the realisation actually implemented).
    w2 : float
        ``omega^2(phi20*)`` (``D_c0 = w2 I`` per (43)).
    axes : int, optional
        2 for paper 1's robot.

    Returns
    -------
    tuple
        ``(Xi, notes)``.
    """
    d1, d0, rest, notes = _split(c_prime)
    rnum = np.trim_zeros(np.asarray(rest.num[0][0], dtype=float), "f")
    if rnum.size == 0:
        a_c = np.zeros((0, 0))
        b_c = np.zeros((0, 1))
        c_c = np.zeros((1, 0))
    else:
        ss = control.ss(rest)
        a_c, b_c, c_c = np.asarray(ss.A), np.asarray(ss.B), np.asarray(ss.C)
    n = a_c.shape[0]
    eye = np.eye(axes)
    A_c = block_diag(*([a_c] * axes)) if n else np.zeros((0, 0))
    B_c0 = block_diag(*([b_c] * axes)) if n else np.zeros((0, axes))
    C_c = block_diag(*([c_c] * axes)) if n else np.zeros((axes, 0))
    D_c0 = (w2 + d0) * eye
    D_c1 = d1 * eye
    B_c1 = np.zeros((axes * n, axes))
    top = np.hstack([np.zeros((axes, axes)), eye, np.zeros((axes, axes * n))])
    mid = np.hstack([-D_c0, -D_c1, -C_c])
    bot = np.hstack([B_c0, B_c1, A_c])
    return np.vstack([top, mid, bot]), notes


def xi_eigenvalues(c_prime: control.TransferFunction, w2: float, axes: int = 2) -> XiCheck:
    """Eigenvalues of Xi (24) and the verdict of the stability theorem's fourth condition."""
    xi, notes = xi_matrix(c_prime, w2, axes)
    ev = np.linalg.eigvals(xi)
    mr = float(np.max(ev.real))
    return XiCheck(eigenvalues=ev, max_real_part=mr, stable=mr < 0.0, order=(xi.shape[0] - 2 * axes) // axes,
                   notes=tuple(notes))


def closed_loop_poles(c_prime: control.TransferFunction, w2: float, eps: float) -> np.ndarray:
    """Roots of ``(s^2 + w2)(1 + eps s)^2 C'_d(s) + C'_n(s)`` (linearised loop (52) closed)."""
    num = np.asarray(c_prime.num[0][0], dtype=float)
    den = np.asarray(c_prime.den[0][0], dtype=float)
    poly = np.polyadd(np.polymul(np.polymul([1.0, 0.0, w2], np.polymul([eps, 1.0], [eps, 1.0])), den), num)
    return np.roots(np.trim_zeros(poly, "f"))


def dominant_damping_ratio(c_prime: control.TransferFunction, w2: float, eps: float) -> float:
    """Damping ratio ``-Re(p) / |p|`` of the least-damped oscillatory pole of `closed_loop_poles`.

    The decay per period of the slowest-decaying oscillation of the linearised loop (52) (the
    damping the phase margin is tuned for); NaN when the loop has no complex poles. Paper 1 tuned
    (56) and (59) to phi_m = 70 deg and (57), (58) to less: their dominant damping ratios are
    ordered the same way.
    """
    poles = closed_loop_poles(c_prime, w2, eps)
    osc = poles[np.abs(poles.imag) > 1e-9 * np.maximum(1.0, np.abs(poles))]
    if osc.size == 0:
        return math.nan
    return float(np.min(-osc.real / np.abs(osc)))


def linear_eps_bound(c_prime: control.TransferFunction, w2: float, eps_max: float = 1.0) -> float:
    """Largest inner-loop time constant for which the linearised loop (52) stays stable.

    A linear counterpart of Table III's ``eps*`` (which the paper obtained from nonlinear simulations
    over the workspace, and which is therefore lower): returns ``eps_max`` if stable up to it, 0 if
    unstable already for a vanishing ``eps``.
    """
    def stable(e: float) -> bool:
        return bool(np.max(closed_loop_poles(c_prime, w2, e).real) < 0.0)

    lo, hi = 1e-7, eps_max
    if not stable(lo):
        return 0.0
    if stable(hi):
        return eps_max
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo
