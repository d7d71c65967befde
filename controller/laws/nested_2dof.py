"""Nested-loop control law of the 2-DOF flexible link (paper 1 Sec. IV-V, VI-D/F/H).

Per sample (measured ``theta1, theta2, Gamma1, Gamma2``; commands ``q1, q2``):

1. Tip estimate (11): ``phi1e = theta1 - Gamma1/(kappa cos theta2)``, ``phi2e = theta2 - Gamma2/kappa``
   (``hpf`` scheme: the torques are first high-pass filtered by ``H_hp(s)``, Sec. VI-F).
2. Tip rates for ``P(x_hat)``: a filtered derivative ``s/(1 + tau_v s)`` of ``phi_e`` (Tustin,
   ``tau_v`` = 10 ms by default). With ``B_c1 = 0, D_c1 = 0`` ((40)-(41)) the linear controller never
   sees the rates; they only enter the Coriolis/centrifugal part of ``P(x_hat)`` in (16), and the
   static law (18) of the ``hpf`` comparator.
3. Reference ``phi*, dphi*, ddphi*`` from the rest-to-rest trajectory.
4. Outer law: ``v = C'(z)(phi_e - phi*) + D_c0 (phi_e - phi*)`` with ``D_c0 = w^2(phi20*) I`` (43)-(46),
   ``C'`` a discrete state-space realisation (17) of the designed controller (Tustin at Ts,
   pre-warped at ``w_c``; see `controller.registry`),
   switched to the target attitude of each move when the move starts (by default only ``D_c0``
   changes, as in paper 1 Sec. VI-G; with ``design_attitude = None`` the registry re-tunes ``C'``
   too; the controller state is kept: the realisations of one controller differ only in gains).
   ``hpf``: the static law (18)
   ``v = Lambda_p (phi_e - phi*) + Lambda_v (dphi_e - dphi*)``.
5. Feedback linearisation (16): ``u_hat = mu^-1(Ka^-1 (ddphi* - v - P(x_hat_e)), phi_e)``.
   (16) as printed has ``phi*`` as the second argument of ``mu^-1``; the closed-loop derivation
   ((23), (29), (68)-(70) and Appendix II (74)-(75)) uses the (estimated) tip angle, which is what
   makes ``mu(mu^-1(a, phi), phi) = a`` cancel the link nonlinearity: we follow the derivation
   (``linearisation_angle = "reference"`` runs the printed form: its residual stiffness ~``Ka``
   moves the link mode onto ``w_c`` and the loop loses its damping).
   ``motor-only``: ``u_hat = theta*`` of (15), no link feedback.
6. Inner loops (`InnerLoopPid`): ``q_i = R1 (u_hat_i - theta_i) - R2 theta_i + Gamma_i/gain_i``,
   saturated at ``+-V_s`` with anti-windup; optionally with the friction remedy of Sec. VI-G (a dead
   zone on the error ahead of the integral action, a gain scale: `controller.design.friction_cycle`).

The law never sees the plant's true tip angle.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from controller.errors import ControlLawError
from controller.law import COMMANDS_2DOF, MEASURED_2DOF
from controller.laws.filters import InnerLoopCoefficients, InnerLoopPid, StateSpaceChannels, TustinFilter
from controller.laws.kinematics import link_drift, mu_inverse, theta_star
from controller.laws.robots import Robot2Dof
from controller.trajectory import RestToRestTrajectory

logger = logging.getLogger(__name__)

__all__ = ["Nested2DofLaw", "OuterRealisation", "StaticGains"]


@dataclass(frozen=True)
class OuterRealisation:
    """Discrete realisation of the linear outer controller for one target attitude.

    Attributes
    ----------
    A, B, C, D : numpy.ndarray
        Discrete state space of ``C'(z)`` (SISO, applied to each axis), from ``phi_e - phi*`` to ``v'``.
    w2 : float
        ``D_c0 = w2 I`` (paper 1 (43)-(45)) [1/s^2].
    phi20 : float
        Target attitude the realisation was tuned for [rad].
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    w2: float
    phi20: float


OuterFactory = Callable[[float], OuterRealisation]
"""Builds the realisation tuned for a target attitude ``phi20*`` (called at construction only)."""


@dataclass(frozen=True)
class StaticGains:
    """Gains of the static feedback-linearisation law (18): ``v_i = lp_i e_i + lv_i de_i``."""

    lambda_pos: tuple[float, float]
    lambda_vel: tuple[float, float]


class Nested2DofLaw:
    """Nested-loop law of paper 1 (see the module docstring for the per-sample equations).

    Parameters
    ----------
    robot : Robot2Dof
        The controller's model of the robot.
    trajectory : RestToRestTrajectory
        Two-axis tip reference ``(phi1*, phi2*)``; checked against Remark 1 at construction.
    inner : pair of InnerLoopDesign-like
        Inner-loop designs of motor 1 and motor 2 (fields ``a2 a1 a0 b2 b1 b0 h gain``).
    sample_time : float
        Ts [s].
    outer : callable, optional
        ``phi20 -> OuterRealisation``: linear outer controller (17) (FOC and comparators).
    static_gains : StaticGains, optional
        Static law (18) instead of a linear controller (the ``hpf`` comparator).
    torque_highpass : (num, den), optional
        Continuous high-pass filter applied to the measured torques before the estimator.
    velocity_tau : float
        Time constant of the tip-rate filtered derivative [s].
    linearisation_angle : {"estimate", "reference"}
        Tip angle given to ``mu^-1`` in (16): the estimate ``phi_e`` (the derivation; default) or
        the reference ``phi*`` ((16) as printed).
    name : str
        Name reported in `signals` and logs.
    dead_zone : pair of float
        Dead zone on the error ahead of each inner PID's integral action [rad] (0: none).
    gain_scale : pair of float
        Factor on every gain of each inner PID (1: as designed).

    Neither ``outer`` nor ``static_gains``: motor control only (``u_hat = theta*``).
    """

    measured: tuple[str, ...] = MEASURED_2DOF
    commands: tuple[str, ...] = COMMANDS_2DOF

    def __init__(
        self,
        *,
        robot: Robot2Dof,
        trajectory: RestToRestTrajectory,
        inner: Sequence[InnerLoopCoefficients],
        sample_time: float,
        outer: OuterFactory | None = None,
        static_gains: StaticGains | None = None,
        torque_highpass: tuple[Sequence[float], Sequence[float]] | None = None,
        velocity_tau: float = 0.01,
        linearisation_angle: str = "estimate",
        name: str = "nested-2dof",
        dead_zone: Sequence[float] = (0.0, 0.0),
        gain_scale: Sequence[float] = (1.0, 1.0),
    ) -> None:
        if outer is not None and static_gains is not None:
            raise ControlLawError("give either a linear outer controller or static gains (18), not both")
        if trajectory.n_axes != 2:
            raise ControlLawError(
                f"the 2-DOF law needs a 2-axis tip trajectory (phi1*, phi2*), got {trajectory.n_axes} axes"
            )
        if len(inner) != 2:
            raise ControlLawError(f"need two inner-loop designs (motor 1, motor 2), got {len(inner)}")
        if not sample_time > 0.0:
            raise ControlLawError(f"sample_time = {sample_time!r} s, it must be > 0")
        if linearisation_angle not in ("estimate", "reference"):
            raise ControlLawError(f"linearisation_angle = {linearisation_angle!r}: choose 'estimate' (the "
                                  "derivation (23), (74)) or 'reference' ((16) as printed)")
        self._mu_at_ref = linearisation_angle == "reference"
        self.name = name
        self.robot = robot
        self.sample_time = float(sample_time)
        self.trajectory = trajectory
        trajectory.check_vertical(robot.Ka, robot.Kg)
        self._Ka = robot.Ka
        self._Kg = robot.Kg
        self._kappa = robot.kappa
        if len(dead_zone) != 2 or len(gain_scale) != 2:
            raise ControlLawError(f"dead_zone {dead_zone!r} and gain_scale {gain_scale!r} need one value per motor")
        self.dead_zone = (float(dead_zone[0]), float(dead_zone[1]))
        self.gain_scale = (float(gain_scale[0]), float(gain_scale[1]))
        self._pid1 = InnerLoopPid(inner[0], self.sample_time, robot.V_s, dead_zone=self.dead_zone[0],
                                  gain_scale=self.gain_scale[0])
        self._pid2 = InnerLoopPid(inner[1], self.sample_time, robot.V_s, dead_zone=self.dead_zone[1],
                                  gain_scale=self.gain_scale[1])
        tau_v = float(velocity_tau)
        if not tau_v > 0.0:
            raise ControlLawError(f"velocity_tau = {velocity_tau!r} s, it must be > 0")
        self._dphi1 = TustinFilter([1.0, 0.0], [tau_v, 1.0], self.sample_time)
        self._dphi2 = TustinFilter([1.0, 0.0], [tau_v, 1.0], self.sample_time)
        self._hp1: TustinFilter | None = None
        self._hp2: TustinFilter | None = None
        if torque_highpass is not None:
            self._hp1 = TustinFilter(*torque_highpass, self.sample_time)
            self._hp2 = TustinFilter(*torque_highpass, self.sample_time)

        self._mode = "motor-only"
        self._realisations: list[StateSpaceChannels] = []
        self._w2s: list[float] = []
        self._ss: StateSpaceChannels | None = None
        if outer is not None:
            self._mode = "linear"
            cache: dict[float, tuple[StateSpaceChannels, float]] = {}
            for target in trajectory.targets():
                phi20 = float(target[1])
                if phi20 not in cache:
                    r = outer(phi20)
                    cache[phi20] = (StateSpaceChannels(r.A, r.B, r.C, r.D, 2), float(r.w2))
                ss, w2 = cache[phi20]
                self._realisations.append(ss)
                self._w2s.append(w2)
            orders = {ss.n for ss in self._realisations}
            if len(orders) != 1:
                raise ControlLawError(f"outer realisations of different orders {sorted(orders)} per target")
            first = self._realisations[0]
            self._ss = StateSpaceChannels(first.A, first.B, first.C, first.D, 2)  # own buffers
        elif static_gains is not None:
            self._mode = "static"
            self._lp = tuple(float(x) for x in static_gains.lambda_pos)
            self._lv = tuple(float(x) for x in static_gains.lambda_vel)
        self._ref = np.zeros((3, 2))
        self.reset()

    # -- ControlLaw --------------------------------------------------------------------------------
    def reset(self) -> None:
        """Return to the just-constructed state (bit-identical reruns)."""
        self._pid1.reset()
        self._pid2.reset()
        self._dphi1.reset()
        self._dphi2.reset()
        if self._hp1 is not None:
            self._hp1.reset()
            self._hp2.reset()
        self._move = -2
        self._w2 = 0.0
        if self._ss is not None:
            self._ss.reset()
        self._u1 = self._u2 = 0.0
        self._phi1e = self._phi2e = 0.0
        self._v1 = self._v2 = 0.0

    def step(self, t: float, measured: np.ndarray, out: np.ndarray) -> None:
        """Commands ``q1, q2`` [V] of the sample at ``t`` (see the module docstring).

        Raises
        ------
        KinematicsError
            If the commanded fictitious input leaves the domain of ``mu^-1`` (10) (a deflection the
            link cannot take: the loop has lost the robot).
        """
        th1 = float(measured[0])
        th2 = float(measured[1])
        g1 = float(measured[2])
        g2 = float(measured[3])
        if self._hp1 is not None:
            gf1 = self._hp1.step(g1)
            gf2 = self._hp2.step(g2)
        else:
            gf1 = g1
            gf2 = g2
        kappa = self._kappa
        ph1 = th1 - gf1 / (kappa * math.cos(th2))
        ph2 = th2 - gf2 / kappa
        dph1 = self._dphi1.step(ph1)
        dph2 = self._dphi2.step(ph2)
        ref = self._ref
        k = self.trajectory.sample(t, ref)
        mode = self._mode
        if mode == "motor-only":
            u1, u2 = theta_star(
                self._Ka, self._Kg,
                float(ref[0, 0]), float(ref[0, 1]), float(ref[1, 0]), float(ref[1, 1]),
                float(ref[2, 0]), float(ref[2, 1]),
            )
        else:
            e1 = ph1 - float(ref[0, 0])
            e2 = ph2 - float(ref[0, 1])
            if mode == "linear":
                if k != self._move:
                    self._retune(k)
                c1, c2 = self._ss.step2(e1, e2)
                w2 = self._w2
                v1 = c1 + w2 * e1
                v2 = c2 + w2 * e2
            else:
                lp = self._lp
                lv = self._lv
                v1 = lp[0] * e1 + lv[0] * (dph1 - float(ref[1, 0]))
                v2 = lp[1] * e2 + lv[1] * (dph2 - float(ref[1, 1]))
            p1, p2 = link_drift(self._Kg, ph2, dph1, dph2)
            Ka = self._Ka
            if self._mu_at_ref:
                a1, a2 = float(ref[0, 0]), float(ref[0, 1])
            else:
                a1, a2 = ph1, ph2
            u1, u2 = mu_inverse(
                (float(ref[2, 0]) - v1 - p1) / Ka, (float(ref[2, 1]) - v2 - p2) / Ka, a1, a2
            )
            self._v1 = v1
            self._v2 = v2
        out[0] = self._pid1.step(u1, th1, g1)
        out[1] = self._pid2.step(u2, th2, g2)
        self._u1 = u1
        self._u2 = u2
        self._phi1e = ph1
        self._phi2e = ph2

    signal_names: tuple[str, ...] = (
        "u_hat1", "u_hat2", "phi1_est", "phi2_est", "phi1_ref", "phi2_ref", "v1", "v2", "w2", "move",
        "saturated1", "saturated2",
    )
    """Names of `read_signals`' entries (and the keys of `signals`)."""

    def read_signals(self, out: np.ndarray) -> None:
        """Write the internal signals of the last sample into ``out`` (order: `signal_names`), no allocation."""
        out[0] = self._u1
        out[1] = self._u2
        out[2] = self._phi1e
        out[3] = self._phi2e
        out[4] = self._ref[0, 0]
        out[5] = self._ref[0, 1]
        out[6] = self._v1
        out[7] = self._v2
        out[8] = self._w2
        out[9] = self._move
        out[10] = self._pid1.saturated
        out[11] = self._pid2.saturated

    def signals(self) -> dict[str, float]:
        """Recorded internal signals: inner-loop references, tip estimates and references, ``v``."""
        values = np.zeros(len(self.signal_names))
        self.read_signals(values)
        return dict(zip(self.signal_names, values.tolist()))

    # -- internals ---------------------------------------------------------------------------------
    def _retune(self, k: int) -> None:
        """Adopt the realisation tuned for the target of move ``k`` (at the move's start)."""
        self._ss.adopt(self._realisations[k + 1])
        self._w2 = self._w2s[k + 1]
        self._move = k

    @property
    def mode(self) -> str:
        """``linear`` (17), ``static`` (18) or ``motor-only``."""
        return self._mode

    @property
    def realisations(self) -> tuple[StateSpaceChannels, ...]:
        """Discrete ``C'(z)`` per rest position of the trajectory (initial, then each move's target)."""
        return tuple(self._realisations)

    @property
    def w2_per_target(self) -> tuple[float, ...]:
        """``D_c0 = w2 I`` per rest position of the trajectory (same indexing as `realisations`)."""
        return tuple(self._w2s)

    @property
    def w2(self) -> float:
        """``D_c0`` in use (0 before the first sample)."""
        return self._w2

    @property
    def static_gains(self) -> StaticGains | None:
        """Gains of the static law (18) (``hpf``), else None."""
        if self._mode != "static":
            return None
        return StaticGains(self._lp, self._lv)
