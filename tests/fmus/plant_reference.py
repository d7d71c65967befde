"""Independent Python oracle of the plant equations, for scipy ``solve_ivp`` references.

The 2-DOF link dynamics are *not* copied from the C model: they are re-derived here with
sympy from the Lagrangian of the point payload (paper 1, Sec. III)

    T = 1/2 m l^2 (dphi2^2 + cos^2(phi2) dphi1^2),   V = m g l sin(phi2),
    U = kappa (1 - cos(beta)),  cos(beta) = cos th2 cos ph2 cos(th1 - ph1) + sin th2 sin ph2,

with the motor angles theta as given functions of time. The motor equations use the
coupling torques of paper 1 eq. (5) as published (typed in again here), and
J ddtheta = tau - v dtheta - Gamma_coup (friction off: the oracle covers the smooth cases).

Kelvin-Voigt link damping with time constant td (the plant's ``link_damping``): the elastic terms
mu_i of paper 1 eq. (3) and the coupling torques G_i of eq. (5) become mu + td dmu/dt and
G + td dG/dt; the time derivatives are taken here by sympy's chain rule on the published
expressions (the C model writes them out by hand).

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


@functools.lru_cache(maxsize=1)
def _damping_rates():
    """d/dt of mu1, mu2 (paper 1 eq. (3)) and G1, G2 (eq. (5)) along the state, by sympy."""
    t = sp.symbols("t")
    kappa = sp.symbols("kappa", positive=True)
    q = [sp.Function(n)(t) for n in ("phi1", "phi2", "theta1", "theta2")]
    ph1, ph2, th1, th2 = q
    mu1 = sp.sin(th1 - ph1) * sp.cos(th2) / sp.cos(ph2)
    mu2 = sp.cos(ph2) * sp.sin(th2) - sp.cos(th1 - ph1) * sp.sin(ph2) * sp.cos(th2)
    G1 = kappa * sp.sin(th1 - ph1) * sp.cos(th2) * sp.cos(ph2)
    G2 = kappa * mu2
    syms = sp.symbols("p1 p2 t1 t2 w1 w2 v1 v2")
    rates = {qi.diff(t): syms[4 + i] for i, qi in enumerate(q)}
    values = {qi: syms[i] for i, qi in enumerate(q)}
    out = []
    for expr in (mu1, mu2, G1, G2):
        d = expr.diff(t).subs(rates).subs(values)
        out.append(sp.lambdify((*syms, kappa), d, "math"))
    return tuple(out)


def coupling_torques(phi1, phi2, theta1, theta2, kappa):
    """Paper 1 eq. (5) (vectorised)."""
    G1 = kappa * np.sin(theta1 - phi1) * np.cos(theta2) * np.cos(phi2)
    G2 = kappa * (np.cos(phi2) * np.sin(theta2) - np.cos(theta1 - phi1) * np.cos(theta2) * np.sin(phi2))
    return G1, G2


def rhs_2dof(p: Params2DOF, motors_locked: bool, tau=(0.0, 0.0), link_damping: float = 0.0):
    """Right-hand side of the 8-state model, state (phi1, phi2, dphi1, dphi2, th1, th2, dth1, dth2)."""
    f1, f2 = _link_accelerations()
    dmu1, dmu2, dG1, dG2 = _damping_rates()
    td = float(link_damping)

    def f(t, y):
        ph1, ph2, w1, w2, th1, th2, dth1, dth2 = y
        a1 = f1(ph1, ph2, w1, w2, th1, th2, p.m_t, p.l, p.g, p.kappa)
        a2 = f2(ph1, ph2, w1, w2, th1, th2, p.m_t, p.l, p.g, p.kappa)
        args = (ph1, ph2, th1, th2, w1, w2, 0.0 if motors_locked else dth1, 0.0 if motors_locked else dth2, p.kappa)
        if td:
            a1 += p.Ka * td * dmu1(*args)
            a2 += p.Ka * td * dmu2(*args)
        if motors_locked:
            return [w1, w2, a1, a2, 0.0, 0.0, 0.0, 0.0]
        G1, G2 = coupling_torques(ph1, ph2, th1, th2, p.kappa)
        if td:
            G1 += td * dG1(*args)
            G2 += td * dG2(*args)
        b1 = (tau[0] - p.v1 * dth1 - G1) / p.J1
        b2 = (tau[1] - p.v2 * dth2 - G2) / p.J2
        return [w1, w2, a1, a2, dth1, dth2, b1, b2]

    return f


def simulate_2dof(p: Params2DOF, y0, t_eval, motors_locked: bool, tau=(0.0, 0.0),
                  link_damping: float = 0.0) -> np.ndarray:
    """Reference solution (DOP853, rtol 1e-11, atol 1e-13); returns array (len(t_eval), 8)."""
    sol = solve_ivp(
        rhs_2dof(p, motors_locked, tau, link_damping),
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


def zero_crossing_frequency(t: np.ndarray, x: np.ndarray, center: float) -> float:
    """Angular frequency from the linearly interpolated crossings of x through ``center``."""
    x = np.asarray(x) - center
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


# ---- FMU driver for the plant tests (fmpy, FMI 2.0 and 3.0) -------------------------------


class PlantRunner:
    """Run a plant FMU step by step through fmpy's FMU2Slave / FMU3Slave.

    Parameters
    ----------
    path
        The ``.fmu`` file.
    params
        Start values by variable name (Float64, Int32, Boolean or String).
    fmi
        2 or 3 (must match the FMU).
    """

    def __init__(self, path, params: dict | None = None, fmi: int = 2):
        from fmpy import extract, read_model_description

        #: log messages of the FMU (errors are always logged by our runtime)
        self.messages: list[str] = []

        self.md = read_model_description(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.fmi = fmi
        self._unzip = extract(str(path))
        kwargs = dict(unzipDirectory=self._unzip, modelIdentifier=self.md.coSimulation.modelIdentifier,
                      instanceName="plant")
        if fmi == 2:
            from fmpy.fmi2 import FMU2Slave

            self.fmu = FMU2Slave(guid=self.md.guid, **kwargs)
            self.fmu.instantiate(loggingOn=False, callbacks=self._fmi2_callbacks())
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        else:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(guid=self.md.guid, **kwargs)

            def log3(env, status, category, message):
                self.messages.append(message.decode("utf-8", "replace"))

            self.fmu.instantiate(loggingOn=False, logMessage=log3)
            self.fmu.enterInitializationMode(startTime=0.0)
        for name, value in (params or {}).items():
            self.set(name, value)
        self.fmu.exitInitializationMode()
        self.t = 0.0

    def _fmi2_callbacks(self):
        from ctypes import byref

        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.logging import addLoggerProxy

        def log2(env, instance_name, status, category, message):
            self.messages.append(message.decode("utf-8", "replace"))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(log2)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))
        self._callbacks = cb  # keep alive
        return cb

    def set(self, name: str, value) -> None:
        v = self.vars[name]
        vr = [v.valueReference]
        f = self.fmu
        if v.type in ("Real", "Float64"):
            (f.setReal if self.fmi == 2 else f.setFloat64)(vr, [float(value)])
        elif v.type in ("Integer", "Int32"):
            (f.setInteger if self.fmi == 2 else f.setInt32)(vr, [int(value)])
        elif v.type == "Boolean":
            f.setBoolean(vr, [bool(value)])
        else:
            f.setString(vr, [str(value)])

    def get(self, name: str):
        v = self.vars[name]
        vr = [v.valueReference]
        f = self.fmu
        if v.type in ("Real", "Float64"):
            return (f.getReal if self.fmi == 2 else f.getFloat64)(vr)[0]
        if v.type in ("Integer", "Int32"):
            return (f.getInteger if self.fmi == 2 else f.getInt32)(vr)[0]
        if v.type == "Boolean":
            return f.getBoolean(vr)[0]
        return f.getString(vr)[0]

    def reset(self, params: dict | None = None) -> None:
        """FMI reset, then initialization with ``params`` again (start time 0)."""
        self.fmu.reset()
        if self.fmi == 2:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=0.0)
        for name, value in (params or {}).items():
            self.set(name, value)
        self.fmu.exitInitializationMode()
        self.t = 0.0

    def step(self, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def run(self, n_steps: int, h: float, outputs, inputs=None) -> dict:
        """n_steps doSteps of size h; ``inputs(t) -> dict`` sets inputs before each step.
        Returns arrays of the outputs at t = 0, h, ..., n_steps h (key "time" too)."""
        rec = {name: [self.get(name)] for name in outputs}
        rec["time"] = [self.t]
        for _ in range(n_steps):
            if inputs is not None:
                for name, value in inputs(self.t).items():
                    self.set(name, value)
            self.step(h)
            for name in outputs:
                rec[name].append(self.get(name))
            rec["time"].append(self.t)
        return {k: np.asarray(v) for k, v in rec.items()}

    def close(self) -> None:
        try:
            self.fmu.terminate()
        except Exception:  # already in the error state
            pass
        self.fmu.freeInstance()
        import shutil

        shutil.rmtree(self._unzip, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def affine_1dof(p: Params1DOF, tau: float, K: float = 0.0, v_env: float = 0.0, theta_c: float = 0.0):
    """(A, b) of dx/dt = A x + b, x = (theta_m, dtheta_m, theta_l, dtheta_l), for a constant
    torque, friction off, written from paper 2's (3), (5), (6) and, in contact with the
    force active (object on the positive side), (13)."""
    m, l, c = p.m, p.l, p.c
    A = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-c / p.J, -p.v / p.J, c / p.J, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [c / (m * l**2), 0.0, -c / (m * l**2) - K / m, -(p.v0 + v_env) / m],
    ])
    b = np.array([0.0, tau / p.J, 0.0, K / m * theta_c])
    return A, b


def propagate_affine(A: np.ndarray, b: np.ndarray, x0, t: float) -> np.ndarray:
    """Exact solution x(t) of dx/dt = A x + b from x(0) = x0 (augmented matrix exponential)."""
    from scipy.linalg import expm

    n = len(x0)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A
    M[:n, n] = b
    E = expm(M * t)
    return E[:n, :n] @ np.asarray(x0, dtype=float) + E[:n, n]


def failed_initialization_log(path, params: dict, fmi: int = 2) -> str:
    """Initialize with ``params``, expecting fmiError; return the FMU's log messages.

    Raises
    ------
    AssertionError
        If the initialization succeeded.
    """
    from fmpy.fmi1 import FMICallException

    runner = PlantRunner.__new__(PlantRunner)
    try:
        PlantRunner.__init__(runner, path, params, fmi=fmi)
    except FMICallException:
        runner.fmu.freeInstance()
        return " ".join(runner.messages)
    runner.close()
    raise AssertionError(f"initialization with {params} succeeded, expected an error")
