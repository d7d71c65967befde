"""Independent Python oracle of the plant equations, for scipy ``solve_ivp`` references.

The 2-DOF link dynamics are *not* copied from the C model: they are re-derived here with
sympy from the Lagrangian of the point payload (paper 1, Sec. III)

    T = 1/2 m l^2 (dphi2^2 + cos^2(phi2) dphi1^2),   V = m g l sin(phi2),
    U = kappa (1 - cos(beta)),  cos(beta) = cos th2 cos ph2 cos(th1 - ph1) + sin th2 sin ph2,

with the motor angles theta as given functions of time. The motor equations use the
coupling torques of paper 1 eq. (5) as published (typed in again here), and
J ddtheta = tau - v dtheta - Gamma_coup (friction off: the oracle covers the smooth cases).

The 1-DOF model is assembled from paper 2's transfer functions (9)-(10) and the motor
(3) with python-control, not from a state-space form of the C code.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp


@dataclass(frozen=True)
class Params2DOF:
    """Parameters of FlexLink2DOF (defaults: paper 1 Tables I and II)."""

    l: float = 0.505
    m_t: float = 0.01
    kappa: float = 0.5686
    g: float = 9.81
    J1: float = 6.2e-3
    J2: float = 1.8e-3
    v1: float = 30.4e-3
    v2: float = 28.5e-3

    @property
    def Ka(self) -> float:
        return self.kappa / (self.m_t * self.l**2)

    @property
    def Kg(self) -> float:
        return self.g / self.l


@functools.lru_cache(maxsize=1)
def _link_accelerations():
    """Euler-Lagrange equations of the payload, solved for (ddphi1, ddphi2) with sympy."""
    t = sp.symbols("t")
    m, l, g, kappa = sp.symbols("m l g kappa", positive=True)
    th1, th2 = sp.symbols("theta1 theta2")
    ph1 = sp.Function("phi1")(t)
    ph2 = sp.Function("phi2")(t)
    T = sp.Rational(1, 2) * m * l**2 * (ph2.diff(t) ** 2 + sp.cos(ph2) ** 2 * ph1.diff(t) ** 2)
    cos_beta = sp.cos(th2) * sp.cos(ph2) * sp.cos(th1 - ph1) + sp.sin(th2) * sp.sin(ph2)
    V = m * g * l * sp.sin(ph2) + kappa * (1 - cos_beta)
    L = T - V
    eqs = [sp.diff(L.diff(q.diff(t)), t) - L.diff(q) for q in (ph1, ph2)]
    a1, a2, w1, w2, p1, p2 = sp.symbols("a1 a2 w1 w2 p1 p2")
    subs = {
        ph1.diff(t, 2): a1,
        ph2.diff(t, 2): a2,
    }
    eqs = [e.subs(subs) for e in eqs]
    subs = {ph1.diff(t): w1, ph2.diff(t): w2}
    eqs = [e.subs(subs) for e in eqs]
    eqs = [e.subs({ph1: p1, ph2: p2}) for e in eqs]
    sol = sp.solve(eqs, [a1, a2], dict=True)[0]
    args = (p1, p2, w1, w2, th1, th2, m, l, g, kappa)
    f1 = sp.lambdify(args, sp.simplify(sol[a1]), "math")
    f2 = sp.lambdify(args, sp.simplify(sol[a2]), "math")
    return f1, f2


def coupling_torques(phi1, phi2, theta1, theta2, kappa):
    """Paper 1 eq. (5) (vectorised)."""
    G1 = kappa * np.sin(theta1 - phi1) * np.cos(theta2) * np.cos(phi2)
    G2 = kappa * (np.cos(phi2) * np.sin(theta2) - np.cos(theta1 - phi1) * np.cos(theta2) * np.sin(phi2))
    return G1, G2


def rhs_2dof(p: Params2DOF, motors_locked: bool, tau=(0.0, 0.0)):
    """Right-hand side of the 8-state model, state (phi1, phi2, dphi1, dphi2, th1, th2, dth1, dth2)."""
    f1, f2 = _link_accelerations()

    def f(t, y):
        ph1, ph2, w1, w2, th1, th2, dth1, dth2 = y
        a1 = f1(ph1, ph2, w1, w2, th1, th2, p.m_t, p.l, p.g, p.kappa)
        a2 = f2(ph1, ph2, w1, w2, th1, th2, p.m_t, p.l, p.g, p.kappa)
        if motors_locked:
            return [w1, w2, a1, a2, 0.0, 0.0, 0.0, 0.0]
        G1, G2 = coupling_torques(ph1, ph2, th1, th2, p.kappa)
        b1 = (tau[0] - p.v1 * dth1 - G1) / p.J1
        b2 = (tau[1] - p.v2 * dth2 - G2) / p.J2
        return [w1, w2, a1, a2, dth1, dth2, b1, b2]

    return f


def simulate_2dof(p: Params2DOF, y0, t_eval, motors_locked: bool, tau=(0.0, 0.0)) -> np.ndarray:
    """Reference solution (DOP853, rtol 1e-11, atol 1e-13); returns array (len(t_eval), 8)."""
    sol = solve_ivp(
        rhs_2dof(p, motors_locked, tau),
        (float(t_eval[0]), float(t_eval[-1])),
        np.asarray(y0, dtype=float),
        method="DOP853",
        t_eval=t_eval,
        rtol=1e-11,
        atol=1e-13,
    )
    if not sol.success:
        raise RuntimeError(f"reference solve_ivp failed: {sol.message}")
    return sol.y.T


def payload_energy(p: Params2DOF, phi1, phi2, dphi1, dphi2, theta1, theta2):
    """Kinetic + gravity + elastic energy of the payload (vectorised)."""
    T = 0.5 * p.m_t * p.l**2 * (dphi2**2 + np.cos(phi2) ** 2 * dphi1**2)
    V = p.m_t * p.g * p.l * np.sin(phi2)
    cos_beta = np.cos(theta2) * np.cos(phi2) * np.cos(theta1 - phi1) + np.sin(theta2) * np.sin(phi2)
    return T + V + p.kappa * (1.0 - cos_beta)


def small_oscillation_frequency(p: Params2DOF) -> float:
    """Paper 1 eq. (45) at phi2 = 0: omega = (Ka^2 - Kg^2)^(1/4) [rad/s]."""
    return (p.Ka**2 - p.Kg**2) ** 0.25


def equilibrium_theta2(phi2: float, p: Params2DOF) -> float:
    """Motor attitude holding the tip statically at phi2: phi2 + asin((Kg/Ka) cos phi2)."""
    return phi2 + math.asin((p.Kg / p.Ka) * math.cos(phi2))


def zero_crossing_frequency(t: np.ndarray, x: np.ndarray) -> float:
    """Angular frequency from the linearly interpolated zero crossings of x - mean(x)."""
    x = np.asarray(x) - np.mean(x)
    idx = np.nonzero(np.signbit(x[:-1]) != np.signbit(x[1:]))[0]
    tc = t[idx] - x[idx] * (t[idx + 1] - t[idx]) / (x[idx + 1] - x[idx])
    if len(tc) < 3:
        raise ValueError("fewer than 3 zero crossings")
    half_period = (tc[-1] - tc[0]) / (len(tc) - 1)
    return math.pi / half_period


# ---- FlexLink1DOF (paper 2) ---------------------------------------------------------------


@dataclass(frozen=True)
class Params1DOF:
    """Parameters of FlexLink1DOF (defaults: paper 2 Tables 1, 2 and eq. (69))."""

    l: float = 0.505
    m: float = 9.98e-3
    c: float = 0.5686
    v0_over_m: float = 0.6
    J: float = 6.18e-3
    v: float = 3.04e-2

    @property
    def v0(self) -> float:
        return self.v0_over_m * self.m

    @property
    def w0(self) -> float:
        return math.sqrt(self.c / (self.m * self.l**2))


def transfer_functions_1dof(p: Params1DOF, K: float = 0.0, v_env: float = 0.0):
    """(G_p, G_Gamma) of paper 2 eqs. (21)-(22) (K = v = 0: free motion (9)-(10))."""
    import control

    a1 = (p.v0 + v_env) / p.m
    a0 = p.w0**2 + K / p.m
    Gp = control.tf([p.w0**2], [1.0, a1, a0])
    GG = control.tf([p.c, p.c * a1, p.c * K / p.m], [1.0, a1, a0])
    return Gp, GG


def torque_to_angles_1dof(p: Params1DOF):
    """Free-motion LTI systems tau -> theta_m and tau -> theta_l: motor (3) with the
    coupling torque fed back through G_Gamma (10), tip through G_p (9)."""
    import control

    motor = control.tf([1.0], [p.J, p.v, 0.0])  # theta_m = (tau - Gamma_c) / (J s^2 + v s)
    Gp, GG = transfer_functions_1dof(p)
    tau_to_thm = control.feedback(motor, GG)
    tau_to_thl = control.series(tau_to_thm, Gp)
    return control.minreal(tau_to_thm, verbose=False), control.minreal(tau_to_thl, verbose=False)


def impedance_breakpoints(rows, l: float) -> np.ndarray:
    """Penetration angles delta_i = Gamma_i / (K_i l^2) (steady state of paper 2 eq. (14))."""
    rows = np.asarray(rows, dtype=float)
    return rows[:, 0] / (rows[:, 1] * l**2)
