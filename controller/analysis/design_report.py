"""Everything the designer wants to know about one design, as plain data (used by ``flexlink design``)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controller.analysis.frequency import LoopMargins, loop_margins, slow_loop
from controller.analysis.realisation_report import grunwald_report, realisation_report
from controller.analysis.sensitivity import low_frequency_slope
from controller.analysis.stability import linear_eps_bound, xi_eigenvalues
from controller.analysis.switching import (QuadraticStabilityRegion, closed_loop_stable, quadratic_stability_region,
                                           table3_check)
from controller.design.force import PAPER2_TABLE3, DalphaDesign, PDEquivalent
from controller.design.inner_loop import InnerLoopDesign
from controller.design.outer import OuterDesign
from controller.errors import AnalysisError


def _margins(m: LoopMargins) -> dict[str, Any]:
    out = {"w_c": m.w_c, "phi_m_deg": m.phi_m_deg, "crossovers": list(m.crossovers)}
    if m.phase_at_deg is not None:
        out["phase_margin_at_design_w_c_deg"] = m.phase_at_deg
    return out


def outer_report(design: OuterDesign, sample_time: float = 2e-3) -> dict[str, Any]:
    """Margins with/without fast dynamics (Table III), sensitivity slope, Xi, eps bound, realisation errors.

    ``discretisation``: the deployed cascade (`controller.deployment.realise_outer`: Tustin with the
    warping correction of `controller.fractional.warp_correction`) against the continuous
    realisation: ``max_magnitude_error_db`` / ``max_phase_error_deg`` from 0.01 rad/s to 0.8 x Nyquist
    (the enforced band), both DC gains, the gain at Nyquist relative to the continuous one, and whether
    `controller.registry.make_law` accepts it (``accepted``, ``refusal``).
    """
    w_res = math.sqrt(design.w2)
    rep: dict[str, Any] = {"design": design.summary()}
    for label, c in (("ideal", design.c_prime_ideal), ("realised", design.c_prime)):
        rep[f"margins_{label}"] = _margins(loop_margins(slow_loop(c, design.w2, design.eps), w_min=w_res))
        rep[f"margins_{label}_without_fast_dynamics"] = _margins(
            loop_margins(slow_loop(c, design.w2, 0.0), w_min=w_res, w_at=design.w_c))
        rep[f"sensitivity_slope_db_per_decade_{label}"] = low_frequency_slope(c, design.w2)
    xi = xi_eigenvalues(design.c_prime, design.w2)
    rep["xi"] = {"max_real_part": xi.max_real_part, "stable": xi.stable, "controller_order": xi.order,
                 "notes": list(xi.notes)}
    rep["linear_eps_bound"] = linear_eps_bound(design.c_prime, design.w2)
    if design.name == "foc":
        rep["realisation_report"] = realisation_report(design.c_prime_ideal, design.c_prime, design.w2,
                                                       design.eps, sample_time=sample_time).as_dict()
    from controller.deployment import realise_outer
    from controller.errors import RealisationError
    from controller.fractional.discretisation import (BOUND_DB, BOUND_DEG, NYQUIST_GAIN_LIMIT,
                                                      check_discretisation, zpk_response)

    tau = sample_time if design.name == "ioc57" else None
    realised = realise_outer(design, sample_time, tau_d=tau, check=False)
    refusal = ""
    try:
        scale = abs(complex(zpk_response(realised.zpk, np.array([1j * design.w_c]))[0]))
        check_discretisation(realised.errors, scale, f"{design.name} at Ts = {sample_time:g} s")
    except RealisationError as exc:
        refusal = str(exc)
    rep["discretisation"] = {"sample_time": sample_time,
                             "structure": f"cascade of {len(realised.discrete.sos)} sections, "
                                          f"{realised.discrete.order} states",
                             "bounds": {"magnitude_db": BOUND_DB, "phase_deg": BOUND_DEG,
                                        "nyquist_gain_ratio": NYQUIST_GAIN_LIMIT},
                             **realised.errors.as_dict(), "accepted": not refusal, "refusal": refusal}
    if design.name == "ioc57":
        rep["discretisation"]["note"] = f"ideal derivative realised as K s/(1 + {sample_time:g} s) (tau_d = Ts)"
    return rep


def _contact_margins(controller: Any, eps: float, robot: Any, K: float, v: float) -> dict[str, Any]:
    plant = robot.plant(K, v)

    def loop(s: Any) -> Any:
        s = np.asarray(s, dtype=complex)
        return controller(s) / (1.0 + eps * s) ** 2 * plant(s)

    w_r = math.sqrt(robot.w0**2 + K / robot.m)
    try:
        m = loop_margins(loop, w_min=w_r)
    except AnalysisError:
        try:
            m = loop_margins(loop, w_min=0.0)
        except AnalysisError:
            return {"K": K, "v": v, "w_c": None, "phi_m_deg": None, "note": "no gain crossover"}
    return {"K": K, "v": v, "w_c": m.w_c, "phi_m_deg": m.phi_m_deg}


def force_report(design: DalphaDesign | PDEquivalent, *, region: bool = True, sample_time: float = 1e-3,
                 memory: int = 500) -> tuple[dict[str, Any], QuadraticStabilityRegion | None]:
    """Free-motion margins, Table 3 margins (Fig. 12), quadratic stability (Theorems 1-2, Fig. 8)."""
    robot = design.robot
    eps = design.eps if isinstance(design, DalphaDesign) else 1.0 / 60.0
    controller = design.c_prime_ideal
    rep: dict[str, Any] = {"design": design.summary()}
    rep["free_motion_stable"] = closed_loop_stable(controller, robot, eps, 0.0, 0.0)
    rep["margins_free_motion"] = _contact_margins(controller, eps, robot, 0.0, 0.0)
    rep["margins_table3"] = [_contact_margins(controller, eps, robot, K, v) for _, K, v in PAPER2_TABLE3]
    rep["table3_switching"] = table3_check(controller, robot, eps)
    reg = None
    if region:
        reg = quadratic_stability_region(controller, robot, eps)
        ok = np.argwhere(reg.box_ok)
        rep["quadratic_stability_region"] = {
            "K_max_grid": float(reg.K_grid[-1]), "v_max_grid": float(reg.v_grid[-1]),
            "largest_K_box_with_v_max": float(reg.K_grid[max(i for i, j in ok if j == len(reg.v_grid) - 1)])
            if any(j == len(reg.v_grid) - 1 for _, j in ok) else None,
            "table3_and_free_motion_inside": reg.all_inside([(K, v) for _, K, v in PAPER2_TABLE3])}
    if isinstance(design, DalphaDesign):
        rep["grunwald_letnikov"] = {
            "sample_time": sample_time, "memory": memory,
            **grunwald_report(design, sample_time, memory).as_dict(),
            "note": "nonzero DC gain of the truncated kernel: an offset gives a constant output, a ramp a "
                    "growing one (GrunwaldLetnikovFilter(remove_dc=True) cancels it)"}
    return rep, reg


def inner_report(design: InnerLoopDesign) -> dict[str, Any]:
    """The PID coefficients and the check that the computed closed loop is ``1/(1+eps s)^2``.

    The friction remedy (``--dead-zone``) is reported by `controller.cli` from `controller.registry.remedy`.
    """
    cl = design.closed_loop()
    num = np.asarray(cl.num[0][0], dtype=float)
    den = np.asarray(cl.den[0][0], dtype=float)
    return {"design": design.as_dict(), "closed_loop_num": num.tolist(), "closed_loop_den": den.tolist(),
            "closed_loop_poles": [complex(p).real for p in np.roots(den)]}
