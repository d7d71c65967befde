"""Real-time control laws of both papers (each implements `controller.law.ControlLaw`).

Modules
-------
nested_2dof
    Paper 1: tip estimator (11), feedback linearisation (16) with the linear controller (17) or the
    static law (18), inner-loop PIDs with coupling-torque compensation, saturation and anti-windup.
force_1dof
    Paper 2: tip control with feedforward (30) and prefilter F = M, D^alpha (43) by
    Grunwald-Letnikov (72)-(73) or PD (42), contact detection (67), the four force-control stages
    with the steady-state test (68).
kinematics
    The link model the 2-DOF law inverts: mu (3), mu^-1 (10), P (2), theta* (15), estimator (11).
filters
    Allocation-free discrete blocks (Tustin filters, state-space channels, the inner-loop PID).
robots
    The controllers' robot models (paper 1 Tables I/II, paper 2 Tables 1/2).

Laws are built by name with `controller.registry.make_law`.
"""

from controller.laws.force_1dof import Force1DofLaw
from controller.laws.nested_2dof import Nested2DofLaw, OuterRealisation, StaticGains
from controller.laws.robots import Robot1Dof, Robot2Dof

__all__ = ["Force1DofLaw", "Nested2DofLaw", "OuterRealisation", "Robot1Dof", "Robot2Dof", "StaticGains"]
