"""Paper comparisons of the built-in campaigns: measured outcome vs. the paper's statement.

Each summary turns the campaign's rows into `Statement` objects -- the paper's claim, the measured
numbers, and whether the claim's *qualitative* content holds in our simulation -- and
`write_summary` writes them to ``summary.txt`` (and ``summary.json``). The numeric thresholds
used to decide "holds" are stated in each statement's text.
"""

from __future__ import annotations

import json
import math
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
    """Fig. 7: four controllers in free motion."""
    r = _by(rows)
    names = ["foc", "ioc57", "ioc58", "ioc59"]
    stable = {n: _stable(r.get(n)) for n in names}
    out = [Statement(
        "all four controllers (56)-(59) make the system asymptotically stable and remove the vibration "
        "(run not diverged, residual vibration < 1e-3 rad)",
        ", ".join(f"{n}: {r[n]['status'] if n in r else 'missing'}, residual "
                  f"{_get(r.get(n), 'residual_vibration_rad'):.2e} rad" for n in names),
        "Fig. 7: the four controllers make the system asymptotically stable",
        all(stable.values()) and all(_get(r.get(n), "residual_vibration_rad") < 1e-3 for n in names))]
    os_ = {n: _get(r.get(n), "overshoot_percent") for n in names}
    ranked = sorted((v, n) for n, v in os_.items() if not math.isnan(v))
    lowest = {n for _, n in ranked[:2]}
    out.append(Statement("the lowest overshoot is given by FOC (56) and (59)",
                         "overshoot: " + ", ".join(f"{n} {v:.3g} %" for n, v in os_.items()),
                         "Fig. 7: lowest overshoot with (56) and (59)", lowest == {"foc", "ioc59"}))
    out.append(Statement("FOC (56) is slightly more damped than (59) (smaller overshoot)",
                         f"overshoot foc {os_['foc']:.3g} %, ioc59 {os_['ioc59']:.3g} %",
                         "Fig. 7: (56) slightly more damped than (59)", _lt(os_["foc"], os_["ioc59"])))
    st = {n: _get(r.get(n), "settling_time_s") for n in names}
    fastest = {n for _, n in sorted((v, n) for n, v in st.items() if not math.isnan(v))[:2]}
    out.append(Statement("the better-damped (56) and (59) (phase margin 70 deg vs 53 and 31 deg) settle fastest "
                         "(2 % band after the move)",
                         "settling time: " + ", ".join(f"{n} {v:.3g} s" for n, v in st.items()),
                         "Fig. 7 / Sec. VI-C: (56) and (59) meet phi_m = 70 deg, (57) and (58) do not",
                         fastest == {"foc", "ioc59"}))
    return out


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
    """Figs. 12-13: friction + noise + offset."""
    r = _by(rows)
    foc, c57, pd, mo = (r.get(n) for n in ("foc", "ioc57", "pd65", "motor-only"))
    e_foc, e_pd = _get(foc, "ss_tip_error_rad"), _get(pd, "ss_tip_error_rad")
    e_pd1 = abs(_get(pd, "ss_error_phi1_rad"))
    v_foc, v_pd, v_mo = (_get(x, "residual_vibration_rad") for x in (foc, pd, mo))
    return [
        Statement("FOC removes the steady tip error due to the sensor offset (< 1e-3 rad)",
                  f"foc {e_foc:.2e} rad ({_get(foc, 'ss_tip_error_mm'):.2f} mm)",
                  "Fig. 12: the FOC effectively removes the steady-state error due to the offset", e_foc < 1e-3),
        Statement("PD (65) keeps a steady tip error of the order of 6e-3 rad (between 3e-3 and 1.2e-2 rad)",
                  f"PD (65): steady tip error {e_pd1:.2e} rad (azimuth), {_get(pd, 'ss_tip_error_mm'):.2f} mm",
                  "PD (65): 6e-3 rad in each component, 5 mm at the tip", 3e-3 < e_pd1 < 1.2e-2),
        Statement("FOC's steady error is much smaller than PD's (5x)", f"foc {e_foc:.2e}, pd65 {e_pd:.2e} rad",
                  "the IOC (65) does not remove the offset error", _lt(5 * e_foc, e_pd)),
        Statement("(57) does not remove the vibration and becomes unstable (diverged / law gave up)",
                  f"(57): status {c57.get('status') if c57 else 'missing'} {(c57 or {}).get('error', '')[:90]}",
                  "Fig. 12: controller (57) is not able to remove vibrations and the system becomes unstable",
                  bool(c57) and (c57.get("status") == "diverged" or bool(c57.get("diverged")))),
        Statement("motor-only control leaves the link vibrating (residual vibration > 10x FOC's)",
                  f"residual vibration: motor-only {v_mo:.2e}, foc {v_foc:.2e}, pd65 {v_pd:.2e} rad",
                  "Figs. 12-13: (56) and (65) remove the vibration, motor-only does not", _lt(10 * v_foc, v_mo)),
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
