"""Paper comparisons of the built-in campaigns: measured outcome vs. the paper's statement.

Each summary turns the campaign's rows into `Statement` objects -- the paper's claim, the measured
numbers, the threshold that decides whether it holds and the sentence or table that threshold comes
from -- and `write_summary` writes them to ``summary.txt`` (and ``summary.json``).

Thresholds are never chosen after seeing a result. Each is one of the constants below, next to the
sentence or table of the paper it is derived from:

* a number the paper prints is compared within the rounding of that number (half a unit of its last
  printed digit: "6x10^-3 rad" -> [5.5e-3, 6.5e-3], "22.37 mm" -> +-0.005 mm);
* "removes" / "negligible" use the paper's own figure for a negligible error: 0.2 mm at the tip
  (Sec. VI-G, "amplitude of 0.2 mm at the tip [...] This error is negligible in phi2");
* a comparison the paper states ("slightly less", "lower", "more damped") is an order relation, with
  no factor the paper does not give;
* numbers the paper computes from its equations ((63)-(64)) are computed here by the same equations;
* the long-hold statements test the remedy paper 1 left to future work: their 1.2x growth bound is
  issue 13's (the paper states none), said so in the statement.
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

#: Link length [m] (paper 1 Table II), for tip distances.
LINK_M = 0.505
#: Target attitude of the paper's experiments [rad] (Sec. VI-G: phi20* = pi/8): azimuth at the tip is l cos(phi2*).
PHI2_STAR = math.pi / 8

NEGLIGIBLE_MM = 0.2
SRC_NEGLIGIBLE = ('Sec. VI-G: "The residual vibration in component phi2 (amplitude of 0.2 mm at the tip) [...] This '
                  'error is negligible in phi2": an error below 0.2 mm at the tip is negligible')
PAPER_RESIDUAL_MM = (2.0, 0.2)
RESIDUAL_HALF_UNIT_MM = (0.5, 0.05)
SRC_RESIDUAL = ('Sec. VI-G: "The residual vibration in component phi2 (amplitude of 0.2 mm at the tip) is considerably '
                'lower than that in phi1 (amplitude of 2 mm at the tip)"; rounding of the printed 2 and 0.2 mm')
PD65_RAD, PD65_HALF_UNIT_RAD = 6e-3, 0.5e-3
PD65_MM, PD65_HALF_UNIT_MM = 5.0, 0.5
SRC_PD65 = ('Sec. VI-G: "The tip position steady-state error using (65) is 6x10^-3 rad in each of its components [...] '
            'an error in the steady-state tip position of 5 mm"; rounding of the printed 6x10^-3 rad and 5 mm')
HPF_E2, HPF_E2_HALF_UNIT = 0.0443, 0.00005
HPF_MM, HPF_MM_HALF_UNIT = 22.37, 0.005
SRC_HPF = ('Sec. VI-F: "e2 = phi2* - phi2 = 0.0443, i.e., a linear error of 22.37 mm. The value of e2 coincides with '
           'the values obtained by solving the right-hand side of (63) and (64)"; rounding of the printed digits')
#: Issue 13 (the paper leaves the remedy to future work and states no bound): "bounded" = growth <= 1.2x.
REMEDY_GROWTH = 1.2
SRC_REMEDY = ('issue 13: "with the remedy the FOC\'s residual vibration stays bounded (growth <= 1.2x between 30 s and '
              '120 s)"; paper 1 Sec. VI-G names the remedy ("It can be reduced by passing the error signal through a '
              'static block with a dead zone and lowering the motor controller gains") and states no bound')


@dataclass(frozen=True)
class Statement:
    """One comparison: what the paper says, what we measured, whether it holds, and why that threshold."""

    claim: str
    measured: str
    paper: str
    holds: bool | None   # None: information only (no claim to check)
    threshold: str = ""  # the number or relation that decides, and the sentence / table it comes from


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


def _within(x: float, centre: float, half_unit: float) -> bool:
    return not math.isnan(x) and abs(x - centre) <= half_unit + 1e-12 * abs(centre)


def mm_phi1(rad: float, phi2: float = PHI2_STAR) -> float:
    """An azimuth error [rad] as a distance at the tip [mm] (``l cos(phi2*)`` per rad)."""
    return 1000.0 * LINK_M * abs(math.cos(phi2)) * abs(rad)


def mm_phi2(rad: float) -> float:
    """An attitude error [rad] as a distance at the tip [mm]."""
    return 1000.0 * LINK_M * abs(rad)


def mm_mean_error(row: dict[str, Any] | None) -> float:
    """Distance at the tip [mm] of the mean (steady) errors of both axes (vibration averages out)."""
    e1, e2 = _get(row, "ss_error_phi1_rad"), _get(row, "ss_error_phi2_rad")
    phi2 = _get(row, "p.phi2_star")
    return math.hypot(mm_phi1(e1, PHI2_STAR if math.isnan(phi2) else phi2), mm_phi2(e2))


def _vib_mm(row: dict[str, Any] | None) -> float:
    return max(_get(row, "residual_vibration_phi1_mm"), _get(row, "residual_vibration_phi2_mm"))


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

    vib = [_vib_mm(r) for r in every]
    return [
        Statement("all four controllers (56)-(59) make the system asymptotically stable and remove the vibration",
                  f"{sum(_stable(r) for r in every)}/{len(every)} runs stable; largest residual vibration at the tip "
                  f"{max(vib):.3g} mm; per move (rad) " + per_move("residual_vibration_rad", ".1e"),
                  "Fig. 7: the four controllers make the system asymptotically stable and remove the vibration",
                  len(every) == len(names) * len(moves) and all(_stable(r) for r in every)
                  and all(_lt(v, NEGLIGIBLE_MM) for v in vib),
                  f"no run diverged and every residual vibration < {NEGLIGIBLE_MM} mm at the tip ({SRC_NEGLIGIBLE})"),
        Statement(f"the lowest overshoot is given by FOC (56) and (59) (on the fastest move without saturation, "
                  f"{m_os:g} s)",
                  "overshoot " + ", ".join(f"{n} {v:.3g} %" for n, v in os_fast.items()),
                  "Fig. 7: the lowest overshoot is provided by (56) and (59)",
                  {n for _, n in ranked[:2]} == {"foc", "ioc59"},
                  "the two lowest overshoots are those of (56) and (59) (order relation of Sec. VI-D)"),
        Statement("FOC (56) is slightly more damped than (59) on every move",
                  "damping ratio (logarithmic decrement of the tip error after the move) " + per_move("damping_ratio", ".3f"),
                  "Fig. 7: FOC (56) provides slightly more damped responses than (59)",
                  all(_lt(zeta[m]["ioc59"], zeta[m]["foc"]) for m in moves),
                  "damping ratio of (56) > that of (59) (order relation of Sec. VI-D)"),
        Statement("the damping follows the phase margins (70 deg for (56), (59); 53.13 deg (57); 30.51 deg (58)): "
                  "measured damping ratios of (56) and (59) above (57), above (58), on every move, as the design "
                  "predicts (least-damped pole of the linearised loop with the inner-loop lag)",
                  "design damping ratio " + ", ".join(f"{n} {v:.3f}" for n, v in design.items())
                  + "; measured: see above",
                  "Sec. VI-D: the lowest overshoot of (56) and (59) is due to their bigger phase margins",
                  ordered(design) and all(ordered(zeta[m]) for m in moves),
                  "the order of Table III's phase margins (70, 70 > 53.13 > 30.51 deg)"),
        Statement("information: overshoot and saturated fraction on every move (the overshoot order changes with "
                  "the speed of the move, the damping order does not)",
                  per_move("overshoot_percent", ".3g") + " (%); saturated " + per_move("saturation_fraction", ".2g"),
                  "-", None),
    ]


def _fig10_set(rows: list[dict[str, Any]], tag: str) -> tuple[list[tuple[str, str, str, bool, str]], dict]:
    """Fig. 10's four statements on one set of rows: (claim, measured, paper, holds, threshold)."""
    r = _by(rows)
    foc, c59 = r.get("foc"), r.get("ioc59")
    phi2 = _get(foc, "p.phi2_star")
    phi2 = PHI2_STAR if math.isnan(phi2) else phi2
    pre = (_get(foc, "pre_ramp_error_phi1_rad"), _get(c59, "pre_ramp_error_phi1_rad"))
    end = (_get(foc, "ramp_end_error_phi1_rad"), _get(c59, "ramp_end_error_phi1_rad"))
    hf = (_get(foc, "hf_u_hat1"), _get(c59, "hf_u_hat1"))
    sat = (_get(foc, "saturation_fraction"), _get(c59, "saturation_fraction"))
    mm_pre = tuple(mm_phi1(x, phi2) for x in pre)
    mm_end = tuple(mm_phi1(x, phi2) for x in end)
    out = [
        (f"{tag}both remove the tip error of the constant offset",
         f"|e1| over the 0.5 s before the ramp: foc {pre[0]:.2e} rad ({mm_pre[0]:.3f} mm), (59) {pre[1]:.2e} rad "
         f"({mm_pre[1]:.3f} mm)",
         "Fig. 10: both controllers efficiently remove the tip position steady-state error caused by the constant offset",
         all(_lt(x, NEGLIGIBLE_MM) for x in mm_pre), f"both < {NEGLIGIBLE_MM} mm at the tip ({SRC_NEGLIGIBLE})"),
        (f"{tag}FOC removes the error of the linearly growing offset, (59) does not (it keeps a steady error)",
         f"|e1| over the last 0.5 s of the ramp: foc {end[0]:.2e} rad ({mm_end[0]:.3f} mm), (59) {end[1]:.2e} rad "
         f"({mm_end[1]:.3f} mm)",
         "Fig. 10: FOC (56) removes the error caused by the linear variation in the offset, while (59) does not",
         _lt(mm_end[0], NEGLIGIBLE_MM) and _lt(end[0], end[1]),
         f"FOC's < {NEGLIGIBLE_MM} mm at the tip ({SRC_NEGLIGIBLE}) and below (59)'s (the order the paper states)"),
        (f"{tag}u_hat1 of FOC has slightly less high-frequency noise than that of (59) (RMS above 20 Hz)",
         f"foc {hf[0]:.3e}, (59) {hf[1]:.3e}",
         "Fig. 10: the control signal yielded by (56) has a high-frequency noise of slightly less amplitude",
         _lt(hf[0], hf[1]), "FOC's < (59)'s (the order the paper states)"),
        (f"{tag}neither saturates the actuators", f"saturated fraction foc {sat[0]:.3g}, (59) {sat[1]:.3g}",
         "Fig. 10: control signals that do not saturate the actuators", max(sat) == 0.0,
         "saturated fraction 0 for both (the paper's words)"),
    ]
    return out, r


def paper1_fig10(rows: list[dict[str, Any]]) -> list[Statement]:
    """Fig. 10: Fig. 9 disturbance, FOC (56)/(67) vs (59); the paper's simulation has no friction.

    Rows with Coulomb friction on (``p.friction`` > 0, issue 13's variant) are reported as
    information: the same criteria, and the remedy ``foc-dz`` beside them.
    """
    off = [r for r in rows if not _get(r, "p.friction") > 0.0]
    on = [r for r in rows if _get(r, "p.friction") > 0.0]
    out = [Statement(c, m, p, h, t) for c, m, p, h, t in _fig10_set(off, "")[0]] if off else []
    if on:
        stmts, r = _fig10_set(on, "friction on (Table I): ")
        for c, m, p, h, t in stmts:
            out.append(Statement(f"information: {c}", f"{m}; the frictionless criterion ({t}) "
                                 f"{'is met' if h else 'is not met'}", "- (Fig. 10 is simulated without friction)",
                                 None))
        dz = r.get("foc-dz")
        if dz is not None:
            out.append(Statement(
                "information: friction on, FOC with the Sec. VI-G remedy (foc-dz)",
                f"|e1| at the end of the ramp {_get(dz, 'ramp_end_error_phi1_rad'):.2e} rad (foc "
                f"{_get(r.get('foc'), 'ramp_end_error_phi1_rad'):.2e}, (59) {_get(r.get('ioc59'), 'ramp_end_error_phi1_rad'):.2e}); "
                f"largest tip error over the ramp {_get(dz, 'ramp_error_rad'):.2e} rad (foc "
                f"{_get(r.get('foc'), 'ramp_error_rad'):.2e}, (59) {_get(r.get('ioc59'), 'ramp_error_rad'):.2e}); "
                f"residual vibration {_get(dz, 'residual_vibration_rad'):.2e} rad (foc "
                f"{_get(r.get('foc'), 'residual_vibration_rad'):.2e}); steady attitude error "
                f"{_get(dz, 'ss_error_phi2_rad'):.2e} rad on the noise-free attitude gauge", "-", None))
    return out


def paper1_fig11(rows: list[dict[str, Any]]) -> list[Statement]:
    """Fig. 11: high-pass-filter scheme, steady attitude error from (63)-(64)."""
    from controller.design.highpass import design_static_gains, hpf_steady_attitude_error  # noqa: PLC0415
    from controller.laws.robots import Robot2Dof  # noqa: PLC0415

    row = rows[0] if rows else None
    e1, e2 = _get(row, "ss_error_phi1_rad"), _get(row, "ss_error_phi2_rad")
    mm = _get(row, "ss_tip_error_mm")
    rb = Robot2Dof()
    lam, _ = design_static_gains(70.0, 20.0)
    phi2 = float(row.get("p.phi2_star", PHI2_STAR)) if row else PHI2_STAR
    pred = abs(hpf_steady_attitude_error(phi2, lam, rb.Ka, rb.Kg))
    return [
        Statement("steady azimuth error e1 = 0", f"e1 = {e1:.2e} rad ({mm_phi1(e1, phi2):.3f} mm at the tip)",
                  "Sec. VI-F: e1 = phi1* - phi1 = 0", _lt(mm_phi1(e1, phi2), NEGLIGIBLE_MM),
                  f"< {NEGLIGIBLE_MM} mm at the tip ({SRC_NEGLIGIBLE})"),
        Statement("the steady attitude error e2 coincides with the value of (63)-(64)",
                  f"|e2| = {abs(e2):.5f} rad; (63)-(64) computed for Table II's robot: {pred:.5f} rad",
                  "Sec. VI-F: the value of e2 coincides with the values obtained by solving (63) and (64)",
                  _within(abs(e2), pred, HPF_E2_HALF_UNIT),
                  f"within {HPF_E2_HALF_UNIT} rad, half a unit of the 4 decimals the paper prints ({SRC_HPF})"),
        Statement("e2 = 0.0443 rad, a linear tip error of 22.37 mm (the paper's numbers)",
                  f"|e2| = {abs(e2):.5f} rad, {mm:.3f} mm at the tip",
                  "Sec. VI-F: e2 = 0.0443, i.e., a linear error of 22.37 mm",
                  _within(abs(e2), HPF_E2, HPF_E2_HALF_UNIT) and _within(mm, HPF_MM, HPF_MM_HALF_UNIT),
                  f"within {HPF_E2_HALF_UNIT} rad and {HPF_MM_HALF_UNIT} mm ({SRC_HPF})"),
    ]


def paper1_experiment(rows: list[dict[str, Any]]) -> list[Statement]:
    """Figs. 12-13: friction + noise + offset on both gauges (medians over the noise repeats)."""
    from campaigns.summaries_extra import pd65_final_value  # noqa: PLC0415

    r = _median_by(rows)
    foc, c57, pd, mo = (r.get(n) for n in ("foc", "ioc57", "pd65", "motor-only"))
    e_pd1, e_pd2 = abs(_get(pd, "ss_error_phi1_rad")), abs(_get(pd, "ss_error_phi2_rad"))
    mm_foc, mm_pd = mm_mean_error(foc), mm_mean_error(pd)
    g57, gfoc = _get(c57, "vibration_growth_phi2"), _get(foc, "vibration_growth_phi2")
    v57, vfoc, vpd, vmo = (_vib_mm(x) for x in (c57, foc, pd, mo))
    mm1, mm2 = _get(foc, "residual_vibration_phi1_mm"), _get(foc, "residual_vibration_phi2_mm")
    sat = {n: _get(r.get(n), "saturation_fraction") for n in ("foc", "ioc57", "pd65")}
    hf = {n: _get(r.get(n), "hf_q1_V") for n in ("foc", "ioc57", "pd65")}
    offset = _get(pd, "p.offset")
    pred = pd65_final_value(offset) if pd is not None else (math.nan, math.nan)
    return [
        Statement("FOC removes the steady tip error due to the sensor offset",
                  f"foc: mean errors {_get(foc, 'ss_error_phi1_rad'):.2e}, {_get(foc, 'ss_error_phi2_rad'):.2e} rad, "
                  f"{mm_foc:.3f} mm at the tip",
                  "Sec. VI-G: the FOC effectively removes the steady-state error due to the offset of the sensor",
                  _lt(mm_foc, NEGLIGIBLE_MM), f"< {NEGLIGIBLE_MM} mm at the tip ({SRC_NEGLIGIBLE})"),
        Statement("PD (65) keeps a steady tip error of 6e-3 rad in each component and 5 mm at the tip",
                  f"PD (65): {e_pd1:.2e} rad (azimuth), {e_pd2:.2e} rad (attitude), {mm_pd:.2f} mm at the tip",
                  "Sec. VI-G: 6x10^-3 rad in each of its components, 5 mm at the tip",
                  all(_within(x, PD65_RAD, PD65_HALF_UNIT_RAD) for x in (e_pd1, e_pd2))
                  and _within(mm_pd, PD65_MM, PD65_HALF_UNIT_MM),
                  f"within {PD65_HALF_UNIT_RAD} rad and {PD65_HALF_UNIT_MM} mm ({SRC_PD65})"),
        Statement("information: PD (65)'s steady error predicted by the final-value theorem for the applied offset",
                  f"offset {offset:g} rad: -d C'(0)/(C'(0) + omega^2) = {pred[0]:.2e} rad (azimuth), {pred[1]:.2e} "
                  "rad (attitude); the paper's offset is not given", "-", None),
        Statement("FOC removes the offset error, the IOC (65) does not",
                  f"foc {mm_foc:.3f} mm, pd65 {mm_pd:.3f} mm at the tip",
                  "Sec. VI-G: the FOC effectively removes the steady-state error due to the offset of the sensor, "
                  "whereas the IOC does not", _lt(mm_foc, NEGLIGIBLE_MM) and _lt(NEGLIGIBLE_MM, mm_pd),
                  f"FOC's below, PD's above {NEGLIGIBLE_MM} mm at the tip ({SRC_NEGLIGIBLE})"),
        Statement("(57) does not remove the vibration and becomes unstable: its attitude vibration keeps growing",
                  f"residual vibration at the tip: (57) {v57:.2f} mm, foc {vfoc:.2f} mm, pd65 {vpd:.2f} mm; phi2 "
                  f"vibration growth over the second half of the run: (57) {g57:.2f}x, foc {gfoc:.2f}x; (57) status "
                  f"{c57.get('status') if c57 else 'missing'}",
                  "Sec. VI-G: (57) is not able to remove vibrations and the system becomes unstable (the amplitude of "
                  "phi2 is gradually increasing in Fig. 12)",
                  _lt(max(vfoc, vpd), v57) and _lt(1.0, g57) and _lt(gfoc, g57),
                  "(57)'s residual vibration above FOC's and PD's (they 'remove the vibration'); its phi2 growth > 1 "
                  "('gradually increasing') and above FOC's (order relations of Sec. VI-G)"),
        Statement("the noise effect is much higher with (57) and (57) saturates the motors, FOC and PD (65) do not",
                  "RMS of q1 above 20 Hz: " + ", ".join(f"{n} {v:.3f} V" for n, v in hf.items())
                  + "; saturated fraction: " + ", ".join(f"{n} {v:.3g}" for n, v in sat.items()),
                  "Sec. VI-G: the effect of high-frequency noise is much higher in controller (57) than in the other "
                  "two controllers; its signal surpasses the saturation limit of the motor",
                  _lt(max(hf["foc"], hf["pd65"]), hf["ioc57"]) and _lt(0.0, sat["ioc57"])
                  and sat["foc"] == 0.0 and sat["pd65"] == 0.0,
                  "(57)'s noise above both others' ('much' is not quantified), its saturated fraction > 0, theirs 0"),
        Statement("motor-only control leaves the link vibrating",
                  f"residual vibration at the tip: motor-only {vmo:.2f} mm, foc {vfoc:.2f} mm, pd65 {vpd:.2f} mm",
                  "Sec. VI-G: (56) and (65) remove the vibration effectively, although a little residual vibration "
                  "remains (2 mm in phi1)",
                  _lt(max(vfoc, vpd), vmo) and _lt(PAPER_RESIDUAL_MM[0] + RESIDUAL_HALF_UNIT_MM[0], vmo),
                  f"above FOC's and PD's and above the paper's residual of (56)/(65), "
                  f"{PAPER_RESIDUAL_MM[0]} + {RESIDUAL_HALF_UNIT_MM[0]} mm ({SRC_RESIDUAL})"),
        Statement("FOC leaves a little residual vibration caused by the motor friction, smaller in phi2 than in "
                  "phi1 (motor 2 has less Coulomb friction)",
                  f"foc residual vibration at the tip: phi1 {mm1:.2f} mm, phi2 {mm2:.2f} mm",
                  "Sec. VI-G: the residual vibration in phi2 is considerably lower than that in phi1",
                  _lt(mm2, mm1), "phi2's < phi1's (the order the paper states)"),
        Statement("FOC's residual vibration is 2 mm at the tip in phi1 and 0.2 mm in phi2",
                  f"phi1 {mm1:.2f} mm, phi2 {mm2:.2f} mm", "Sec. VI-G: amplitude of 2 mm (phi1), 0.2 mm (phi2)",
                  _within(mm1, PAPER_RESIDUAL_MM[0], RESIDUAL_HALF_UNIT_MM[0])
                  and _within(mm2, PAPER_RESIDUAL_MM[1], RESIDUAL_HALF_UNIT_MM[1]),
                  f"within {RESIDUAL_HALF_UNIT_MM[0]} and {RESIDUAL_HALF_UNIT_MM[1]} mm ({SRC_RESIDUAL})"),
    ]


def _summaries() -> dict[str, Callable[[list[dict[str, Any]]], list[Statement]]]:
    from campaigns.summaries_extra import paper1_long_hold, paper2_force, robustness_map  # noqa: PLC0415

    return {
        "paper1-fig7": paper1_fig7,
        "paper1-fig10": paper1_fig10,
        "paper1-fig11": paper1_fig11,
        "paper1-experiment": paper1_experiment,
        "paper1-long-hold": paper1_long_hold,
        "paper2-force": paper2_force,
        "robustness-map": robustness_map,
    }


SUMMARY_NAMES: tuple[str, ...] = ("paper1-fig7", "paper1-fig10", "paper1-fig11", "paper1-experiment",
                                  "paper1-long-hold", "paper2-force", "robustness-map")


def summarise(name: str, rows: list[dict[str, Any]]) -> list[Statement]:
    """The statements of summary ``name``."""
    try:
        func = _summaries()[name]
    except KeyError:
        raise CampaignError(f"no summary '{name}'; summaries: {', '.join(SUMMARY_NAMES)}") from None
    return func(rows)


def render(name: str, statements: list[Statement]) -> str:
    """Plain-text summary (each checked statement with its threshold and the source of the threshold)."""
    lines = [f"Campaign {name}: measured outcome vs. the paper", ""]
    for s in statements:
        tag = "info" if s.holds is None else ("holds" if s.holds else "DOES NOT HOLD")
        lines.append(f"[{tag}] {s.claim}")
        lines.append(f"    measured:  {s.measured}")
        lines.append(f"    paper:     {s.paper}")
        if s.threshold:
            lines.append(f"    threshold: {s.threshold}")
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
