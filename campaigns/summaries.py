"""Paper comparisons of the built-in campaigns: measured outcome vs. the paper's statement.

Each summary turns the campaign's rows into `Statement` objects -- the paper's claim, the measured
numbers, and whether the claim's *qualitative* content holds in our simulation -- and
`write_summary` writes them to ``summary.txt`` (and ``summary.json``). The numeric thresholds
used to decide "holds" are stated in each statement's text.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from campaigns.errors import CampaignError
from campaigns.store import atomic_write_text


@dataclass(frozen=True)
class Statement:
    """One comparison: what the paper says, what we measured, whether it holds."""

    claim: str
    measured: str
    paper: str
    holds: bool | None   # None: information only (no claim to check)


def _by(rows: list[dict[str, Any]], key: str = "p.controller") -> dict[Any, dict[str, Any]]:
    return {r.get(key): r for r in rows}


def _median_by(rows: list[dict[str, Any]], key: str = "p.controller") -> dict[Any, dict[str, Any]]:
    """One row per ``key`` value: numeric columns are the median over its repeats (noise seeds).

    ``status`` is ``ok`` only when every repeat is ok, and ``diverged`` is true when any repeat
    diverged, so that a statement about typical figures is not decided by one noise realisation
    while a failure in any of them still shows.
    """
    groups: dict[Any, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(r.get(key), []).append(r)
    out: dict[Any, dict[str, Any]] = {}
    for name, group in groups.items():
        merged = dict(group[0])
        for col in merged:
            if all(isinstance(r.get(col), (int, float)) and not isinstance(r.get(col), bool) for r in group):
                finite = [v for v in (_get(r, col) for r in group) if not math.isnan(v)]
                merged[col] = statistics.median(finite) if finite else math.nan
        bad = [r for r in group if r.get("status") != "ok"]
        merged["status"] = bad[0].get("status") if bad else "ok"
        merged["error"] = bad[0].get("error", "") if bad else ""
        merged["diverged"] = any(bool(r.get("diverged")) for r in group)
        merged["repeats"] = len(group)
        out[name] = merged
    return out


def _get(row: dict[str, Any] | None, key: str) -> float:
    if row is None:
        return math.nan
    v = row.get(key)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


def _stable(row: dict[str, Any] | None) -> bool:
    return row is not None and row.get("status") == "ok" and not row.get("diverged")


def _lt(a: float, b: float) -> bool:
    return not (math.isnan(a) or math.isnan(b)) and a < b


def paper1_fig7(rows: list[dict[str, Any]]) -> list[Statement]:
    """Fig. 7: four controllers in free motion (swept over the move duration)."""
    names = ["foc", "ioc57", "ioc58", "ioc59"]
    moves = sorted({_get(r, "p.move_duration") for r in rows if not math.isnan(_get(r, "p.move_duration"))})
    if not moves:
        moves = [math.nan]
    at = {m: {r.get("p.controller"): r for r in rows if _get(r, "p.move_duration") == m or math.isnan(m)}
          for m in moves}

    def per_move(key: str, fmt: str) -> str:
        return "; ".join(f"{m:g} s move: " + ", ".join(f"{n} {format(_get(at[m].get(n), key), fmt)}" for n in names)
                         for m in moves)

    every = [r for m in moves for r in at[m].values()]
    # the overshoot is compared on the fastest move no controller saturates on (the paper's inner
    # loop is tuned "to move the actuators as quick as possible without saturating" them)
    clean = [m for m in moves if all(_get(x, "saturation_fraction") == 0.0 for x in at[m].values())]
    m_os = clean[0] if clean else moves[-1]
    fast = at[m_os]
    os_fast = {n: _get(fast.get(n), "overshoot_percent") for n in names}
    ranked = sorted((v, n) for n, v in os_fast.items() if not math.isnan(v))
    zeta = {m: {n: _get(at[m].get(n), "damping_ratio") for n in names} for m in moves}
    design = {n: _get(fast.get(n), "design_damping_ratio") for n in names}

    def ordered(z: dict[str, float]) -> bool:   # (56) and (59) above (57), (57) above (58)
        return (min(z["foc"], z["ioc59"]) > z["ioc57"] > z["ioc58"]) if not any(map(math.isnan, z.values())) \
            else False

    return [
        Statement("all four controllers (56)-(59) make the system asymptotically stable and remove the vibration "
                  "(no run diverged, residual vibration < 1e-3 rad in every run)",
                  f"{sum(_stable(r) for r in every)}/{len(every)} runs stable; residual vibration "
                  + per_move("residual_vibration_rad", ".1e") + " rad",
                  "Fig. 7: the four controllers make the system asymptotically stable and remove the vibration",
                  len(every) == len(names) * len(moves) and all(_stable(r) for r in every)
                  and all(_get(r, "residual_vibration_rad") < 1e-3 for r in every)),
        Statement(f"the lowest overshoot is given by FOC (56) and (59) (on the fastest move without saturation, "
                  f"{m_os:g} s)",
                  "overshoot " + ", ".join(f"{n} {v:.3g} %" for n, v in os_fast.items()),
                  "Fig. 7: the lowest overshoot is provided by (56) and (59)",
                  {n for _, n in ranked[:2]} == {"foc", "ioc59"}),
        Statement("FOC (56) is slightly more damped than (59): larger damping ratio (logarithmic decrement of the "
                  "tip error after the move) on every move",
                  "damping ratio " + per_move("damping_ratio", ".3f"),
                  "Fig. 7: FOC (56) provides slightly more damped responses than (59)",
                  all(_lt(zeta[m]["ioc59"], zeta[m]["foc"]) for m in moves)),
        Statement("the damping follows the phase margins (70 deg for (56), (59); 53 deg (57); 31 deg (58)): measured "
                  "damping ratios of (56) and (59) above (57), above (58), on every move, as the design predicts "
                  "(least-damped pole of the linearised loop with the inner-loop lag)",
                  "design damping ratio " + ", ".join(f"{n} {v:.3f}" for n, v in design.items())
                  + "; measured: see above",
                  "Sec. VI-D: the lowest overshoot of (56) and (59) is due to their bigger phase margins",
                  ordered(design) and all(ordered(zeta[m]) for m in moves)),
        Statement("information: overshoot and saturated fraction on every move (the overshoot order changes with "
                  "the speed of the move, the damping order does not)",
                  per_move("overshoot_percent", ".3g") + " (%); saturated " + per_move("saturation_fraction", ".2g"),
                  "-", None),
    ]


def paper1_fig10(rows: list[dict[str, Any]]) -> list[Statement]:
    """Fig. 10: Fig. 9 disturbance, FOC (56)/(67) vs (59)."""
    r = _by(rows)
    foc, c59 = r.get("foc"), r.get("ioc59")
    # the disturbed (azimuth) axis, as Fig. 10 shows phi1
    pre = (_get(foc, "pre_ramp_error_phi1_rad"), _get(c59, "pre_ramp_error_phi1_rad"))
    end = (_get(foc, "ramp_end_error_phi1_rad"), _get(c59, "ramp_end_error_phi1_rad"))
    hf = (_get(foc, "hf_u_hat1"), _get(c59, "hf_u_hat1"))
    sat = (_get(foc, "saturation_fraction"), _get(c59, "saturation_fraction"))
    return [
        Statement("both remove the tip error of the constant offset (|e1| just before the ramp < 1e-3 rad)",
                  f"foc {pre[0]:.2e} rad, (59) {pre[1]:.2e} rad",
                  "Fig. 10: both controllers efficiently remove the error caused by the constant offset",
                  max(pre) < 1e-3 if not any(map(math.isnan, pre)) else False),
        Statement("FOC removes the error of the linearly growing offset, (59) keeps a steady error "
                  "(|e1| at the end of the ramp: (59) > 2x FOC)",
                  f"foc {end[0]:.2e} rad, (59) {end[1]:.2e} rad",
                  "Fig. 10: FOC (56) removes the ramp error, (59) yields a steady-state error",
                  _lt(2.0 * end[0], end[1])),
        Statement("u_hat1 of FOC has slightly less high-frequency noise than that of (59) (RMS above 20 Hz)",
                  f"foc {hf[0]:.3e}, (59) {hf[1]:.3e}",
                  "Fig. 10: the control signal of (56) has a noise of slightly less amplitude", _lt(hf[0], hf[1])),
        Statement("neither saturates the actuators", f"saturated fraction foc {sat[0]:.3g}, (59) {sat[1]:.3g}",
                  "Fig. 10: control signals that do not saturate the actuators", max(sat) == 0.0),
    ]


def paper1_fig11(rows: list[dict[str, Any]]) -> list[Statement]:
    """Fig. 11: high-pass-filter scheme, steady attitude error from (63)-(64)."""
    import math as _m

    from controller.design.highpass import design_static_gains, hpf_steady_attitude_error  # noqa: PLC0415
    from controller.laws.robots import Robot2Dof  # noqa: PLC0415

    row = rows[0] if rows else None
    e1, e2 = _get(row, "ss_error_phi1_rad"), _get(row, "ss_error_phi2_rad")
    mm = _get(row, "ss_tip_error_mm")
    rb = Robot2Dof()
    lam, _ = design_static_gains(70.0, 20.0)
    phi2 = float(row.get("p.phi2_star", _m.pi / 8)) if row else _m.pi / 8
    pred = hpf_steady_attitude_error(phi2, lam, rb.Ka, rb.Kg)
    return [
        Statement("steady azimuth error e1 = 0 (|e1| < 1e-3 rad)", f"e1 = {e1:.2e} rad", "e1 = 0",
                  abs(e1) < 1e-3),
        Statement("steady attitude error e2 = 0.0443 rad (within 5 %), as (63)-(64) predict",
                  f"|e2| = {abs(e2):.4f} rad; (63)-(64) computed: {abs(pred):.4f} rad", "e2 = 0.0443 rad",
                  abs(abs(e2) - 0.0443) < 0.05 * 0.0443),
        Statement("linear tip error 22.37 mm (within 5 %)", f"{mm:.2f} mm", "22.37 mm",
                  abs(mm - 22.37) < 0.05 * 22.37),
    ]


def paper1_experiment(rows: list[dict[str, Any]]) -> list[Statement]:
    """Figs. 12-13: friction + noise + offset on both gauges (medians over the noise repeats)."""
    r = _median_by(rows)
    foc, c57, pd, mo = (r.get(n) for n in ("foc", "ioc57", "pd65", "motor-only"))
    e_foc, e_pd = _get(foc, "ss_tip_error_rad"), _get(pd, "ss_tip_error_rad")
    e_pd1, e_pd2 = abs(_get(pd, "ss_error_phi1_rad")), abs(_get(pd, "ss_error_phi2_rad"))
    mm_pd = _get(pd, "ss_tip_error_mm")
    v_foc, v_57, v_pd, v_mo = (_get(x, "residual_vibration_rad") for x in (foc, c57, pd, mo))
    g57, gfoc = _get(c57, "vibration_growth_phi2"), _get(foc, "vibration_growth_phi2")
    mm1, mm2 = _get(foc, "residual_vibration_phi1_mm"), _get(foc, "residual_vibration_phi2_mm")
    sat = {n: _get(r.get(n), "saturation_fraction") for n in ("foc", "ioc57", "pd65")}
    hf = {n: _get(r.get(n), "hf_q1_V") for n in ("foc", "ioc57", "pd65")}
    return [
        Statement("FOC removes the steady tip error due to the sensor offset (< 1e-3 rad)",
                  f"foc {e_foc:.2e} rad ({_get(foc, 'ss_tip_error_mm'):.2f} mm)",
                  "Fig. 12: the FOC effectively removes the steady-state error due to the offset", e_foc < 1e-3),
        Statement("PD (65) keeps a steady tip error of 6e-3 rad in each component and 5 mm at the tip (all "
                  "three within 30 %)",
                  f"PD (65): {e_pd1:.2e} rad (azimuth), {e_pd2:.2e} rad (attitude), {mm_pd:.2f} mm at the tip",
                  "PD (65): 6e-3 rad in each of its components, 5 mm at the tip",
                  all(abs(x - 6e-3) < 0.3 * 6e-3 for x in (e_pd1, e_pd2)) and abs(mm_pd - 5.0) < 0.3 * 5.0),
        Statement("FOC's steady error is much smaller than PD's (5x)", f"foc {e_foc:.2e}, pd65 {e_pd:.2e} rad",
                  "the IOC (65) does not remove the offset error", _lt(5 * e_foc, e_pd)),
        Statement("(57) does not remove the vibration (residual vibration > 5x FOC's) and becomes unstable: its "
                  "attitude vibration keeps growing (> 2x over the second half of the run after the move), FOC's "
                  "does not (< 1.5x)",
                  f"residual vibration (57) {v_57:.2e} rad, foc {v_foc:.2e} rad; phi2 vibration growth (57) "
                  f"{g57:.2f}x, foc {gfoc:.2f}x; (57) status {c57.get('status') if c57 else 'missing'}",
                  "Fig. 12: (57) is not able to remove vibrations and the system becomes unstable (the amplitude "
                  "of phi2 is gradually increasing)",
                  _lt(5 * v_foc, v_57) and _lt(2.0, g57) and _lt(gfoc, 1.5)),
        Statement("the noise effect is much higher with (57) (RMS of q1 above 20 Hz > 3x FOC's and PD's) and (57) "
                  "saturates the motors, FOC and PD (65) do not",
                  "hf q1: " + ", ".join(f"{n} {v:.3f} V" for n, v in hf.items()) + "; saturated fraction: "
                  + ", ".join(f"{n} {v:.3g}" for n, v in sat.items()),
                  "Fig. 13 / Sec. VI-G: the effect of high-frequency noise is much higher in (57); its signal "
                  "surpasses the saturation limit of the motor",
                  _lt(3 * max(hf["foc"], hf["pd65"]), hf["ioc57"]) and _lt(0.0, sat["ioc57"])
                  and sat["foc"] == 0.0 and sat["pd65"] == 0.0),
        Statement("motor-only control leaves the link vibrating (residual vibration > 3x FOC's and PD's)",
                  f"residual vibration: motor-only {v_mo:.2e}, foc {v_foc:.2e}, pd65 {v_pd:.2e} rad",
                  "Figs. 12-13: (56) and (65) remove the vibration (motor control alone does not)",
                  _lt(3 * max(v_foc, v_pd), v_mo)),
        Statement("FOC leaves a little residual vibration caused by the motor friction, smaller in phi2 than in "
                  "phi1 (motor 2 has less Coulomb friction)",
                  f"foc residual vibration at the tip: phi1 {mm1:.2f} mm, phi2 {mm2:.2f} mm",
                  "Sec. VI-G: residual vibration 2 mm at the tip in phi1, 0.2 mm in phi2",
                  _lt(mm2, mm1)),
    ]


def paper2_force(rows: list[dict[str, Any]]) -> list[Statement]:
    """Paper 2 Figs. 13-15: free motion and contact at 0.1 and 0.13 N m."""
    free = [r for r in rows if r.get("p.env_enabled") is False]
    contact = [r for r in rows if r.get("p.env_enabled") is not False]
    out = [Statement("free motion: good tip tracking (steady tip error < 1e-3 rad, no contact)",
                     ", ".join(f"{_get(r, 'ss_tip_error_rad'):.2e} rad" for r in free),
                     "Fig. 13: a good tracking of the trajectory of the link tip is achieved",
                     bool(free) and all(_stable(r) and _get(r, "ss_tip_error_rad") < 1e-3 and not r.get("contact")
                                        for r in free))]
    for r in contact:
        ref = _get(r, "p.torque_ref")
        ok = (_stable(r) and bool(r.get("contact")) and _get(r, "contact_detection_delay_s") < 0.1
              and abs(_get(r, "ss_force_error_Nm")) < 0.05 * ref)
        out.append(Statement(
            f"contact at {ref:g} N m: impact detected (< 0.1 s), steady torque error negligible (< 5 %), stable",
            f"detection delay {_get(r, 'contact_detection_delay_s') * 1e3:.0f} ms, steady torque error "
            f"{_get(r, 'ss_force_error_Nm'):.2e} N m, rebounds {_get(r, 'rebounds'):.0f}, "
            f"quadratic-stability verdict {r.get('quad_stable')}",
            "Figs. 14-15: the impact detection performs adequately, good force control, stable in all cases",
            ok))
    out.append(Statement("theory: Table 3's impedances and free motion lie in a quadratically stable box",
                         ", ".join(str(r.get("quad_stable")) for r in rows),
                         "Sec. 4: Table 3 fulfils the quadratic-stability conditions",
                         all(r.get("quad_stable") is True for r in rows)))
    return out


def robustness_map(rows: list[dict[str, Any]]) -> list[Statement]:
    """Robustness map: which controllers reject offset and ramp."""
    by_ctrl: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_ctrl.setdefault(r.get("p.controller"), []).append(r)

    def worst(name: str, key: str, cond: Callable[[dict[str, Any]], bool]) -> float:
        vals = [_get(r, key) for r in by_ctrl.get(name, []) if cond(r) and _stable(r)]
        return max(vals) if vals else math.nan

    offset_only = lambda r: _get(r, "p.ramp_slope") == 0.0 and _get(r, "p.offset") > 0  # noqa: E731
    ramps = lambda r: _get(r, "p.ramp_slope") > 0  # noqa: E731
    out = []
    lines = []
    for name in by_ctrl:
        n_div = sum(1 for r in by_ctrl[name] if not _stable(r))
        lines.append(f"{name}: worst offset-only error {worst(name, 'ss_tip_error_rad', offset_only):.2e} rad, "
                     f"worst ramp-end azimuth error {worst(name, 'ramp_end_error_phi1_rad', ramps):.2e} rad, "
                     f"{n_div}/{len(by_ctrl[name])} runs not ok")
    measured = "; ".join(lines)
    if "foc" in by_ctrl and "pd65" in by_ctrl:
        f, p = worst("foc", "ss_tip_error_rad", offset_only), worst("pd65", "ss_tip_error_rad", offset_only)
        out.append(Statement("FOC rejects a constant offset, PD (65) does not (worst offset-only error: PD > 5x FOC)",
                             f"foc {f:.2e}, pd65 {p:.2e} rad", "Sec. VI: C'(0) = 0 removes the offset error; (65) "
                             "violates it", _lt(5 * f, p)))
    if "foc" in by_ctrl and "ioc59" in by_ctrl:
        f, c = worst("foc", "ramp_end_error_phi1_rad", ramps), worst("ioc59", "ramp_end_error_phi1_rad", ramps)
        out.append(Statement("FOC has a smaller error under ramp drift than (59) (worst azimuth error at the end "
                             "of the ramp)",
                             f"foc {f:.2e}, ioc59 {c:.2e} rad", "Sec. VI-E: (56) gives zero steady error to ramps, "
                             "(59) a constant one", _lt(f, c)))
    out.append(Statement("per-controller overview", measured, "-", None))
    return out


SUMMARIES: dict[str, Callable[[list[dict[str, Any]]], list[Statement]]] = {
    "paper1-fig7": paper1_fig7,
    "paper1-fig10": paper1_fig10,
    "paper1-fig11": paper1_fig11,
    "paper1-experiment": paper1_experiment,
    "paper2-force": paper2_force,
    "robustness-map": robustness_map,
}


def summarise(name: str, rows: list[dict[str, Any]]) -> list[Statement]:
    """The statements of summary ``name``."""
    try:
        func = SUMMARIES[name]
    except KeyError:
        raise CampaignError(f"no summary '{name}'; summaries: {', '.join(SUMMARIES)}") from None
    return func(rows)


def render(name: str, statements: list[Statement]) -> str:
    """Plain-text summary."""
    lines = [f"Campaign {name}: measured outcome vs. the paper", ""]
    for s in statements:
        tag = "info" if s.holds is None else ("holds" if s.holds else "DOES NOT HOLD")
        lines.append(f"[{tag}] {s.claim}")
        lines.append(f"    measured: {s.measured}")
        lines.append(f"    paper:    {s.paper}")
    checked = [s for s in statements if s.holds is not None]
    lines += ["", f"{sum(bool(s.holds) for s in checked)} of {len(checked)} statements hold."]
    return "\n".join(lines) + "\n"


def write_summary(spec: Any, rows: list[dict[str, Any]], out_dir: Path) -> Path:
    """Write ``summary.txt`` and ``summary.json`` for ``spec.summary``; returns the text file."""
    statements = summarise(spec.summary, rows)
    path = Path(out_dir) / "summary.txt"
    atomic_write_text(path, render(spec.name, statements))
    atomic_write_text(Path(out_dir) / "summary.json", json.dumps([asdict(s) for s in statements], indent=1))
    return path
