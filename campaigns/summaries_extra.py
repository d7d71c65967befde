"""Paper comparisons of the long-hold, paper-2 and robustness-map campaigns (see `campaigns.summaries`
for the statements' structure and where every threshold comes from)."""

from __future__ import annotations

import math
from typing import Any

from campaigns.summaries import (NEGLIGIBLE_MM, PAPER_RESIDUAL_MM, PHI2_STAR, REMEDY_GROWTH, SRC_NEGLIGIBLE,
                                 SRC_REMEDY, SRC_RESIDUAL, Statement, _get, _lt, _median_by, _stable, mm_phi1)


def pd65_final_value(offset: float, phi2: float = PHI2_STAR) -> tuple[float, float]:
    """PD (65)'s steady tip error for a sensor offset ``d`` on both gauges: ``|d C'(0) / (C'(0) + omega^2)|``.

    Final-value theorem on paper 1 (60), ``S_phi(0) = -C'(0) / (C'(0) + omega^2(phi20*))``, with the
    deployed design (`controller.registry.outer_design`); the same on both axes (``D_c0 = omega^2 I``).
    """
    if math.isnan(offset):
        return math.nan, math.nan
    from controller.registry import outer_design  # noqa: PLC0415

    d = outer_design("pd65", phi2)
    c0 = float(d.params["Kp"])
    e = abs(offset * c0 / (c0 + d.w2))
    return e, e


def paper1_long_hold(rows: list[dict[str, Any]]) -> list[Statement]:
    """Issue 13's long hold: the friction limit cycle with and without the Sec. VI-G remedy."""
    r = _median_by(rows)
    foc, dz, c59, pd, mo = (r.get(n) for n in ("foc", "foc-dz", "ioc59", "pd65", "motor-only"))
    early = _get(dz or foc, "hold_early_s")
    late = _get(dz or foc, "hold_late_s")

    def grow(row: dict[str, Any] | None) -> str:
        return (f"phi1 {_get(row, 'hold_vibration_early_phi1_rad'):.2e} -> {_get(row, 'hold_vibration_late_phi1_rad'):.2e}"
                f" rad ({_get(row, 'hold_vibration_growth_phi1'):.2f}x), phi2 "
                f"{_get(row, 'hold_vibration_early_phi2_rad'):.2e} -> {_get(row, 'hold_vibration_late_phi2_rad'):.2e} rad "
                f"({_get(row, 'hold_vibration_growth_phi2'):.2f}x)")

    g_dz = _get(dz, "hold_vibration_growth")
    out = [
        Statement(f"with the remedy the FOC's residual vibration stays bounded between {early:g} s and {late:g} s "
                  "after the move",
                  f"foc-dz: {grow(dz)}; larger axis {_get(dz, 'hold_vibration_growth'):.2f}x; status "
                  f"{dz.get('status') if dz else 'missing'}",
                  "Sec. VI-G: [the residual vibration] can be reduced by passing the error signal through a static "
                  "block with a dead zone and lowering the motor controller gains (left to future work)",
                  _stable(dz) and not math.isnan(g_dz) and g_dz <= REMEDY_GROWTH,
                  f"growth of the larger axis' vibration <= {REMEDY_GROWTH}x ({SRC_REMEDY})"),
        Statement("the remedy reduces the FOC's residual vibration",
                  f"vibration {late:g} s after the move (larger axis): foc-dz {_get(dz, 'hold_vibration_late_rad'):.2e} "
                  f"rad, foc {_get(foc, 'hold_vibration_late_rad'):.2e} rad",
                  "Sec. VI-G: it can be reduced by passing the error signal through a static block with a dead zone "
                  "and lowering the motor controller gains",
                  _lt(_get(dz, "hold_vibration_late_rad"), _get(foc, "hold_vibration_late_rad")),
                  "foc-dz's < foc's (the order the paper states)"),
        Statement("with the remedy the FOC's tip error over the ramp stays below (59)'s",
                  f"largest tip error over the ramp: foc-dz {_get(dz, 'ramp_error_rad'):.2e} rad, (59) "
                  f"{_get(c59, 'ramp_error_rad'):.2e} rad, foc {_get(foc, 'ramp_error_rad'):.2e} rad",
                  "Sec. VI-E: (56) yields zero steady-state error to ramp disturbances, unlike (59), which yields a "
                  "constant steady-state error",
                  _lt(_get(dz, "ramp_error_rad"), _get(c59, "ramp_error_rad")),
                  "foc-dz's < (59)'s (issue 13's statement; the order Sec. VI-E states)"),
        Statement("information: without the remedy (the friction limit cycle of Sec. VI-G)",
                  f"foc: {grow(foc)}; (59): {grow(c59)}; pd65: {grow(pd)}; motor-only: {grow(mo)}", "-", None),
        Statement("information: what the remedy costs and leaves",
                  f"foc-dz steady tip error {_get(dz, 'ss_tip_error_rad'):.2e} rad (foc {_get(foc, 'ss_tip_error_rad'):.2e}); "
                  f"residual vibration at the tip phi1 {_get(dz, 'residual_vibration_phi1_mm'):.2f} mm, phi2 "
                  f"{_get(dz, 'residual_vibration_phi2_mm'):.2f} mm (foc {_get(foc, 'residual_vibration_phi1_mm'):.2f}, "
                  f"{_get(foc, 'residual_vibration_phi2_mm'):.2f} mm; paper's FOC: {PAPER_RESIDUAL_MM[0]:g}, "
                  f"{PAPER_RESIDUAL_MM[1]:g} mm, {SRC_RESIDUAL})", "-", None),
    ]
    return out


def paper2_force(rows: list[dict[str, Any]]) -> list[Statement]:
    """Paper 2 Figs. 13-15: free motion and contact at 0.1 and 0.13 N m.

    Paper 2 prints no tolerance for these statements; the thresholds are the methodology's own order of
    events (Sec. 3.5) and the law's definitions of "negligible" (stage 4's tolerance).
    """
    free = [r for r in rows if r.get("p.env_enabled") is False]
    contact = [r for r in rows if r.get("p.env_enabled") is not False]
    out = [Statement("free motion: good tracking without a false contact detection",
                     ", ".join(f"steady tip error {_get(r, 'ss_tip_error_rad'):.2e} rad, contact {r.get('contact')}, "
                               f"detection delay {_get(r, 'contact_detection_delay_s')}" for r in free),
                     "Fig. 13: a good tracking of the trajectory of the link tip is achieved",
                     bool(free) and all(_stable(r) and not r.get("contact")
                                        and math.isnan(_get(r, "contact_detection_delay_s")) for r in free),
                     "stable, never detected: the free-motion tracking error stays below (67)'s threshold gamma, which "
                     "'depends on the maximum trajectory tracking error allowed during the free motion' (Sec. 3.4)")]
    for r in contact:
        ref = _get(r, "p.torque_ref")
        tol = _get(r, "p.law.force_tolerance")
        if math.isnan(tol):
            from controller.registry import default_parameters  # noqa: PLC0415

            tol = float(default_parameters("1dof")["force_tolerance"])
        delay, reach = _get(r, "contact_detection_delay_s"), _get(r, "torque_reach_delay_s")
        ok = (_stable(r) and bool(r.get("contact")) and _lt(delay, reach)
              and abs(_get(r, "ss_force_error_Nm")) <= tol * ref)
        out.append(Statement(
            f"contact at {ref:g} N m: impact detected before the torque reaches its reference, negligible steady "
            "torque error, stable",
            f"detection {delay * 1e3:.0f} ms after the first contact, torque reaches the reference after "
            f"{reach * 1e3:.0f} ms; steady torque error {_get(r, 'ss_force_error_Nm'):.2e} N m "
            f"({100 * _get(r, 'ss_force_error_Nm') / ref:.2f} %), rebounds {_get(r, 'rebounds'):.0f}, "
            f"quadratic-stability verdict {r.get('quad_stable')}",
            "Figs. 14-15: the impact detection algorithm performs adequately; the stage 4 of the force control "
            "methodology is necessary to make the error in the steady-state negligible; stable in all cases",
            ok, "detection (t1) before the torque reaches its reference (t2): the order of stages 2-3 of Sec. 3.5; "
                f"|steady error| <= {100 * tol:g} % of the reference, the law's stage-4 tolerance (its definition "
                "of 'negligible'; the paper gives no number)"))
    out.append(Statement("theory: Table 3's impedances and free motion lie in a quadratically stable box",
                         ", ".join(str(r.get("quad_stable")) for r in rows),
                         "Sec. 4: Table 3 fulfils the quadratic-stability conditions",
                         all(r.get("quad_stable") is True for r in rows), "every run's verdict is True"))
    return out


def robustness_map(rows: list[dict[str, Any]]) -> list[Statement]:
    """Robustness map: which controllers reject offset and ramp."""
    by_ctrl: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_ctrl.setdefault(r.get("p.controller"), []).append(r)

    def worst(name: str, key: str, cond: Any) -> float:
        vals = [_get(r, key) for r in by_ctrl.get(name, []) if cond(r) and _stable(r)]
        return max(vals) if vals else math.nan

    offset_only = lambda r: _get(r, "p.ramp_slope") == 0.0 and _get(r, "p.offset") > 0  # noqa: E731
    ramps = lambda r: _get(r, "p.ramp_slope") > 0  # noqa: E731
    lines = []
    for name in by_ctrl:
        n_div = sum(1 for r in by_ctrl[name] if not _stable(r))
        lines.append(f"{name}: worst offset-only error {worst(name, 'ss_tip_error_rad', offset_only):.2e} rad, "
                     f"worst ramp-end azimuth error {worst(name, 'ramp_end_error_phi1_rad', ramps):.2e} rad, "
                     f"{n_div}/{len(by_ctrl[name])} runs not ok")
    out = []
    if "foc" in by_ctrl and "pd65" in by_ctrl:
        f, p = worst("foc", "ss_tip_error_rad", offset_only), worst("pd65", "ss_tip_error_rad", offset_only)
        # the larger axis error, counted at the tip as an azimuth error (the smaller of the two scales)
        out.append(Statement("FOC rejects a constant offset, PD (65) does not",
                             f"worst offset-only error: foc {f:.2e} rad ({mm_phi1(f):.3f} mm), pd65 {p:.2e} rad "
                             f"({mm_phi1(p):.3f} mm)", "Sec. VI: C'(0) = 0 removes the offset error; (65) violates it",
                             _lt(mm_phi1(f), NEGLIGIBLE_MM) and _lt(NEGLIGIBLE_MM, mm_phi1(p)),
                             f"FOC's below, PD's above {NEGLIGIBLE_MM} mm at the tip ({SRC_NEGLIGIBLE})"))
    if "foc" in by_ctrl and "ioc59" in by_ctrl:
        f, c = worst("foc", "ramp_end_error_phi1_rad", ramps), worst("ioc59", "ramp_end_error_phi1_rad", ramps)
        out.append(Statement("FOC has a smaller error under ramp drift than (59) (worst azimuth error at the end "
                             "of the ramp)", f"foc {f:.2e}, ioc59 {c:.2e} rad",
                             "Sec. VI-E: (56) gives zero steady error to ramps, (59) a constant one", _lt(f, c),
                             "FOC's < (59)'s (the order the paper states)"))
    out.append(Statement("per-controller overview", "; ".join(lines), "-", None))
    return out
