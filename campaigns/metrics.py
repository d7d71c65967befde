"""Metrics of one run, computed from its recorded time series (definitions: ``docs/campaigns.md``).

All functions take plain numpy arrays sampled on a uniform time grid ``t`` [s] so that they can be
tested on synthetic signals with known answers. `metrics_2dof` and `metrics_1dof` combine them for
the recorded columns of the built-in systems.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Limit [rad] on |tip angle error| beyond which a run counts as diverged.
DIVERGENCE_LIMIT = 1.0
#: Cut-off [Hz] of the "high-frequency content" metrics (above paper 1's w_c = 20 rad/s ~ 3.2 Hz
#: and the link resonance ~2.3 Hz by a decade of margin for the controller's bandwidth).
HF_CUTOFF_HZ = 20.0
#: Settling band: fraction of the move amplitude (with a floor of 1 mrad).
SETTLING_FRACTION = 0.02
SETTLING_FLOOR = 1e-3
#: Damping-ratio estimate: extrema below this |error| [rad] are noise, and at most this many are used.
DAMPING_FLOOR = 1e-5
DAMPING_PEAKS = 6
#: Window [s] of the "just before the ramp" and "end of the ramp" errors.
RAMP_WINDOW = 0.5
#: Hold times [s after the end of the move] of the long-hold vibration metrics (issue 13: "growth
#: between 30 s and 120 s"); a shorter run uses a quarter of its hold and its end instead.
HOLD_EARLY_S = 30.0
HOLD_LATE_S = 120.0


def _window(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    return (t >= t0 - 1e-12) & (t <= t1 + 1e-12)


def steady_state_error(t: np.ndarray, e: np.ndarray, window: float) -> float:
    """Mean of ``e`` over the final ``window`` seconds (signed)."""
    m = t >= t[-1] - window - 1e-12
    return float(np.mean(e[m]))


def max_abs_between(t: np.ndarray, e: np.ndarray, t0: float, t1: float) -> float:
    """``max |e(t)|`` for ``t0 <= t <= t1`` (NaN when no sample lies in the interval)."""
    m = _window(t, t0, t1)
    return float(np.max(np.abs(e[m]))) if np.any(m) else math.nan


def mean_abs_between(t: np.ndarray, e: np.ndarray, t0: float, t1: float) -> float:
    """Mean of ``|e(t)|`` for ``t0 <= t <= t1`` (NaN when no sample lies in the interval)."""
    m = _window(t, t0, t1)
    return float(np.mean(np.abs(e[m]))) if np.any(m) else math.nan


def iae(t: np.ndarray, e: np.ndarray) -> float:
    """Integral of the absolute error ``int |e| dt`` (trapezoidal rule)."""
    return float(np.trapezoid(np.abs(e), t))


def overshoot_percent(t: np.ndarray, y: np.ndarray, y0: float, y1: float, t_start: float) -> float:
    """Overshoot of a move from ``y0`` to ``y1`` [% of ``|y1 - y0|``], 0 if none, NaN for no move.

    ``100 max_{t >= t_start} ((y - y1) sign(y1 - y0)) / |y1 - y0|``, clipped at 0.
    """
    delta = y1 - y0
    if abs(delta) < 1e-12:
        return math.nan
    m = t >= t_start - 1e-12
    over = np.max((y[m] - y1) * math.copysign(1.0, delta)) / abs(delta)
    return float(max(0.0, 100.0 * over))


def settling_time(t: np.ndarray, e: np.ndarray, band: float, t_from: float) -> float:
    """Time after ``t_from`` until ``|e|`` stays within ``band`` for good.

    0 if it never leaves the band after ``t_from``; NaN if the last sample is outside it (the run
    does not settle).
    """
    m = t >= t_from - 1e-12
    tt, ee = t[m], np.abs(e[m])
    outside = np.nonzero(ee > band)[0]
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last == tt.size - 1:
        return math.nan
    return float(tt[last + 1] - t_from)


def residual_vibration(t: np.ndarray, x: np.ndarray, window: float) -> float:
    """Half the peak-to-peak of ``x`` minus its straight-line fit over the final ``window`` seconds."""
    m = t >= t[-1] - window - 1e-12
    tt, xx = t[m], x[m]
    if xx.size < 3:
        return 0.0
    coef = np.polyfit(tt - tt[0], xx, 1)
    r = xx - np.polyval(coef, tt - tt[0])
    return float(0.5 * (np.max(r) - np.min(r)))


def extrema(e: np.ndarray) -> np.ndarray:
    """Indices of the local extrema of ``e``: where its first difference changes sign (a flat top once,
    at its first sample)."""
    d = np.diff(e)
    nz = np.nonzero(d)[0]
    if nz.size < 2:
        return np.zeros(0, dtype=int)
    s = np.sign(d[nz])
    turns = np.nonzero(s[1:] != s[:-1])[0]
    return nz[turns] + 1


def damping_ratio(t: np.ndarray, e: np.ndarray, t_from: float, floor: float = DAMPING_FLOOR,
                  max_peaks: int = DAMPING_PEAKS) -> float:
    """Damping ratio of the oscillation of ``e`` after ``t_from``, by the logarithmic decrement.

    The extrema of ``e`` after ``t_from`` with ``|e|`` above ``floor`` (at most ``max_peaks``,
    alternating in sign, i.e. half a period apart) are fitted by ``ln|e_k| = a - delta k`` (least
    squares); ``delta`` is the decrement per half period and ``zeta = delta / sqrt(pi^2 + delta^2)``.
    For ``e = A exp(-zeta w t) cos(w_d t)`` this returns ``zeta``. NaN with fewer than three such
    extrema (no measurable oscillation); a growing oscillation gives a negative value.
    """
    m = t >= t_from - 1e-12
    ee = e[m]
    idx = extrema(ee)
    peaks: list[float] = []
    last_sign = 0.0
    for i in idx:
        v = float(ee[i])
        if abs(v) <= floor or math.copysign(1.0, v) == last_sign:
            if peaks and abs(v) <= floor:
                break                    # the oscillation has decayed into the floor
            continue                     # not alternating: a ripple on one side of zero
        peaks.append(abs(v))
        last_sign = math.copysign(1.0, v)
        if len(peaks) == max_peaks:
            break
    if len(peaks) < 3:
        return math.nan
    k = np.arange(len(peaks), dtype=float)
    delta = -float(np.polyfit(k, np.log(peaks), 1)[0])
    return delta / math.sqrt(math.pi ** 2 + delta ** 2)


def vibration_growth(t: np.ndarray, x: np.ndarray, t_from: float, window: float) -> float:
    """Growth of the residual vibration over the second half of the interval after ``t_from``.

    ``residual_vibration`` over the final ``window`` divided by the same measure over the window
    centred half-way between ``t_from`` (the end of the move) and the end of the run: > 1 when the
    vibration keeps growing (a slowly unstable loop, paper 1 Fig. 12's "the amplitude of phi2 is
    gradually increasing"), ~1 once it is stationary (e.g. a friction limit cycle), < 1 while it
    decays. NaN when the two windows overlap or the earlier one is flat.
    """
    t_end = float(t[-1])
    t_early = 0.5 * (t_from + t_end) - 0.5 * window
    if t_early < t_from - 1e-12 or t_early + window > t_end - window + 1e-12:
        return math.nan
    m = _window(t, t_early, t_early + window)
    early = residual_vibration(t[m], x[m], window)
    late = residual_vibration(t, x, window)
    return late / early if early > 0.0 else math.nan


def rms(x: np.ndarray) -> float:
    """Root mean square."""
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def hf_rms(x: np.ndarray, dt: float, f_cut: float = HF_CUTOFF_HZ) -> float:
    """RMS of the part of ``x`` above ``f_cut`` [Hz] (Parseval on the one-sided DFT).

    A sinusoid of amplitude A at a frequency above ``f_cut`` gives ``A / sqrt(2)``; content below
    ``f_cut`` (and the mean) contributes nothing.
    """
    n = x.size
    if n < 4:
        return math.nan
    spec = np.fft.rfft(x)
    freq = np.fft.rfftfreq(n, dt)
    w = np.full(spec.size, 2.0)
    w[0] = 1.0
    if n % 2 == 0:
        w[-1] = 1.0
    sel = freq > f_cut
    return float(math.sqrt(np.sum(w[sel] * np.abs(spec[sel]) ** 2)) / n)


def fraction_true(flags: np.ndarray) -> float:
    """Fraction of samples with ``flag > 0.5`` (Boolean signals are recorded as 0/1)."""
    return float(np.mean(flags > 0.5)) if flags.size else math.nan


def saturation_fraction(flags: list[np.ndarray], commands: list[np.ndarray], v_s: float | None) -> float:
    """Fraction of samples in which any amplifier saturates.

    An amplifier saturates when its flag is set (``|u| > V_s``) or, with ``v_s`` given, when the
    command already sits at the limit (``|q| >= v_s``: the controller's own clipping).
    """
    sat = np.zeros(flags[0].shape, dtype=bool)
    for f in flags:
        sat |= f > 0.5
    if v_s is not None:
        limit = v_s * (1.0 - 1e-9)
        for q in commands:
            sat |= np.abs(q) >= limit
    return fraction_true(sat.astype(float))


def diverged(errors: list[np.ndarray], limit: float = DIVERGENCE_LIMIT) -> bool:
    """True if any value is non-finite or any ``|error|`` exceeds ``limit``."""
    for e in errors:
        if not np.all(np.isfinite(e)) or np.max(np.abs(e)) > limit:
            return True
    return False


def first_time(t: np.ndarray, cond: np.ndarray) -> float:
    """First time ``cond`` holds (NaN if never)."""
    idx = np.nonzero(cond)[0]
    return float(t[idx[0]]) if idx.size else math.nan


def contact_detection_delay(t: np.ndarray, in_contact: np.ndarray, stage: np.ndarray) -> float:
    """Time from the first physical contact to the controller's detection (stage >= 2) [s]."""
    t_c = first_time(t, in_contact > 0.5)
    t_d = first_time(t, stage >= 2)
    if math.isnan(t_c) or math.isnan(t_d):
        return math.nan
    return t_d - t_c


def rebounds(contact_count: np.ndarray) -> float:
    """Contact intervals after the first one (NaN if the tip never touched)."""
    n = float(np.max(contact_count)) if contact_count.size else 0.0
    return max(0.0, n - 1.0) if n >= 1.0 else math.nan


# -- per robot ------------------------------------------------------------------------------------
def hold_times(t_from: float, t_end: float) -> tuple[float, float]:
    """Ends of the early and late windows of `hold_vibration`, in seconds after ``t_from``.

    ``(HOLD_EARLY_S, HOLD_LATE_S)`` when the run holds that long after ``t_from`` (the end of the
    move), else a quarter of the hold and the whole hold.
    """
    hold = t_end - t_from
    if hold >= HOLD_LATE_S - 1e-9:
        return HOLD_EARLY_S, HOLD_LATE_S
    return 0.25 * hold, hold


def hold_vibration(t: np.ndarray, x: np.ndarray, t_from: float, window: float) -> tuple[float, float, float]:
    """``(early, late, late / early)``: `residual_vibration` over the windows that end `hold_times` after
    ``t_from`` (NaN when a window does not fit after ``t_from``; the ratio NaN when ``early`` is 0)."""
    e_s, l_s = hold_times(t_from, float(t[-1]))
    vals = []
    for end in (t_from + e_s, t_from + l_s):
        if end - window < t_from - 1e-9 or end > t[-1] + 1e-9:
            vals.append(math.nan)
            continue
        m = _window(t, end - window, end)
        vals.append(residual_vibration(t[m], x[m], window))
    early, late = vals
    return early, late, (late / early if early > 0.0 else math.nan)


def _move_metrics(t: np.ndarray, y: np.ndarray, e: np.ndarray, y0: float, y1: float, move: tuple[float, float],
                  ) -> tuple[float, float]:
    band = max(SETTLING_FLOOR, SETTLING_FRACTION * abs(y1 - y0))
    return overshoot_percent(t, y, y0, y1, move[0]), settling_time(t, e, band, move[1])


def metrics_2dof(data: dict[str, np.ndarray], *, ref: np.ndarray, targets: tuple[tuple[float, float], ...],
                 move: tuple[float, float], l: float, ss_window: float, ramp: tuple[float, float] | None,
                 dt: float, v_s: float | None = None) -> dict[str, Any]:
    """Metrics of a 2-DOF run.

    Parameters
    ----------
    data : dict
        Recorded columns (``plant.phi1``, ``plant.phi2``, ``port.q1``, ``port.q2``, ``u_hat1``,
        ``u_hat2``, ``amp1.saturated``, ``amp2.saturated``, ``time``).
    ref : numpy.ndarray
        Tip reference, shape ``(n, 2)`` [rad].
    targets : ((phi1_0, phi2_0), (phi1*, phi2*))
        Rest positions before and after the move.
    move : (start, end) of the move [s].
    l : float
        Link length [m] (tip positions).
    ss_window : float
        Final window of the steady-state metrics [s].
    ramp : (start, end) of the disturbance ramp or None.
    dt : float
        Sampling period of the record [s].
    v_s : float, optional
        Amplifier saturation [V]: a command ``|q| >= v_s`` counts as saturated even when the
        controller clipped it already (the amplifiers then never see more than ``v_s``).
    """
    t = data["time"]
    phi = np.column_stack([data["plant.phi1"], data["plant.phi2"]])
    e = ref - phi
    out: dict[str, Any] = {}
    ss = [steady_state_error(t, e[:, i], ss_window) for i in range(2)]
    out["ss_error_phi1_rad"], out["ss_error_phi2_rad"] = ss
    out["ss_tip_error_rad"] = float(max(abs(x) for x in ss))
    p_ref = _tip(ref, l)
    p = _tip(phi, l)
    dist = np.linalg.norm(p_ref - p, axis=1)
    out["ss_tip_error_mm"] = 1000.0 * steady_state_error(t, dist, ss_window)
    emax = np.max(np.abs(e), axis=1)
    out["ramp_error_rad"] = max_abs_between(t, emax, *ramp) if ramp else math.nan
    for name, sig in (("", emax), ("_phi1", e[:, 0]), ("_phi2", e[:, 1])):
        out[f"pre_ramp_error{name}_rad"] = (mean_abs_between(t, sig, ramp[0] - RAMP_WINDOW, ramp[0]) if ramp
                                            else math.nan)
        out[f"ramp_end_error{name}_rad"] = (mean_abs_between(t, sig, ramp[1] - RAMP_WINDOW, ramp[1]) if ramp
                                            else math.nan)
    out["iae"] = iae(t, e[:, 0]) + iae(t, e[:, 1])
    os_st = [_move_metrics(t, phi[:, i], e[:, i], targets[0][i], targets[1][i], move) for i in range(2)]
    shoots = [x[0] for x in os_st if not math.isnan(x[0])]
    out["overshoot_percent"] = max(shoots) if shoots else math.nan
    settle = [x[1] for x in os_st]
    out["settling_time_s"] = math.nan if any(math.isnan(s) for s in settle) else max(settle)
    vib = [residual_vibration(t, e[:, i], ss_window) for i in range(2)]
    out["residual_vibration_phi1_rad"], out["residual_vibration_phi2_rad"] = vib
    out["residual_vibration_rad"] = max(vib)
    # at the tip: an azimuth swing moves it by l cos(phi2) dphi1, an attitude swing by l dphi2
    c2 = abs(math.cos(targets[-1][1]))
    out["residual_vibration_phi1_mm"] = 1000.0 * l * c2 * vib[0]
    out["residual_vibration_phi2_mm"] = 1000.0 * l * vib[1]
    zetas = [damping_ratio(t, e[:, i], move[1]) for i in range(2)]
    out["damping_ratio_phi1"], out["damping_ratio_phi2"] = zetas
    valid = [z for z in zetas if not math.isnan(z)]
    out["damping_ratio"] = min(valid) if valid else math.nan
    for i in range(2):
        out[f"vibration_growth_phi{i + 1}"] = vibration_growth(t, e[:, i], move[1], ss_window)
    e_s, l_s = hold_times(move[1], float(t[-1]))
    out["hold_early_s"], out["hold_late_s"] = e_s, l_s
    hv = [hold_vibration(t, e[:, i], move[1], ss_window) for i in range(2)]
    for i, (early, late, growth) in enumerate(hv):
        out[f"hold_vibration_early_phi{i + 1}_rad"] = early
        out[f"hold_vibration_late_phi{i + 1}_rad"] = late
        out[f"hold_vibration_growth_phi{i + 1}"] = growth
    early = [x[0] for x in hv]
    late = [x[1] for x in hv]
    out["hold_vibration_early_rad"] = max(early) if not any(map(math.isnan, early)) else math.nan
    out["hold_vibration_late_rad"] = max(late) if not any(map(math.isnan, late)) else math.nan
    out["hold_vibration_growth"] = (out["hold_vibration_late_rad"] / out["hold_vibration_early_rad"]
                                    if out["hold_vibration_early_rad"] > 0.0 else math.nan)
    for sig in ("u_hat1", "u_hat2"):
        if sig in data:
            out[f"rms_{sig}"] = rms(data[sig] - np.mean(data[sig]))
            out[f"hf_{sig}"] = hf_rms(data[sig], dt)
    for sig in ("q1", "q2"):
        out[f"rms_{sig}_V"] = rms(data[f"port.{sig}"])
        out[f"hf_{sig}_V"] = hf_rms(data[f"port.{sig}"], dt)
    out["saturation_fraction"] = saturation_fraction([data["amp1.saturated"], data["amp2.saturated"]],
                                                     [data["port.q1"], data["port.q2"]], v_s)
    out["diverged"] = diverged([e[:, 0], e[:, 1]])
    return out


def _tip(phi: np.ndarray, l: float) -> np.ndarray:
    c2 = np.cos(phi[:, 1])
    return l * np.column_stack([c2 * np.cos(phi[:, 0]), c2 * np.sin(phi[:, 0]), np.sin(phi[:, 1])])


def metrics_1dof(data: dict[str, np.ndarray], *, ref: np.ndarray, torque_ref: float, l: float,
                 ss_window: float, ramp: tuple[float, float] | None, dt: float,
                 v_s: float | None = None) -> dict[str, Any]:
    """Metrics of a 1-DOF (force control) run.

    ``ref`` is the tip-angle reference the law followed (``theta_l_ref``); in contact the steady
    metrics are about the coupling torque ``Gamma_c`` against ``torque_ref``. ``v_s``: as in
    `metrics_2dof`.
    """
    t = data["time"]
    th = data["plant.theta_l"]
    e = ref - th
    out: dict[str, Any] = {}
    contact = data["plant.in_contact"]
    touched = bool(np.any(contact > 0.5))
    out["contact"] = touched
    ss_e = steady_state_error(t, e, ss_window)
    out["ss_tip_error_rad"] = abs(ss_e)
    out["ss_tip_error_mm"] = 1000.0 * l * abs(ss_e)
    out["ramp_error_rad"] = max_abs_between(t, e, *ramp) if ramp else math.nan
    out["iae"] = iae(t, e)
    gam = data["plant.Gamma_c"]
    out["ss_force_error_Nm"] = steady_state_error(t, gam, ss_window) - torque_ref if touched else math.nan
    out["ss_contact_force_N"] = steady_state_error(t, data["plant.F_contact"], ss_window)
    out["force_overshoot_percent"] = (100.0 * max(0.0, float(np.max(gam)) - torque_ref) / torque_ref
                                      if touched else math.nan)
    out["contact_time_s"] = first_time(t, contact > 0.5)
    out["contact_detection_delay_s"] = contact_detection_delay(t, contact, data["stage"]) if "stage" in data \
        else math.nan
    # paper 2 Sec. 3.5: detection (t1) must come before the torque reaches its reference (t2)
    out["torque_reach_delay_s"] = (first_time(t, gam >= torque_ref) - out["contact_time_s"]) if touched else math.nan
    out["rebounds"] = rebounds(data["plant.contact_count"])
    out["residual_vibration_Nm"] = residual_vibration(t, gam, ss_window)
    out["rms_q_V"] = rms(data["port.q"])
    out["hf_q_V"] = hf_rms(data["port.q"], dt)
    out["saturation_fraction"] = saturation_fraction([data["amp.saturated"]], [data["port.q"]], v_s)
    out["diverged"] = diverged([e])
    return out
