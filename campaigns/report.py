"""``flexlink campaign report RESULTS``: PNG plots and one HTML page from a results folder.

Contents (each section only when the data allow it):

* response plots like paper 1 Figs. 7 / 10 / 11 (tip angles vs. reference, u_hat1) and Fig. 13
  (q1 and u_hat1), or paper 2 Figs. 13-15 (tip / motor angle, coupling torque) for the 1-DOF robot,
  from the saved time series: one figure per scenario (combination of the swept parameters other
  than the controller, first repeat), each comparing up to `MAX_RESPONSES` runs, for up to
  `MAX_RESPONSE_GROUPS` scenarios (`response_groups`);
* robustness maps: a metric over two swept parameters, one panel per controller (other swept
  parameters averaged); with a single numeric swept parameter, every main metric against it,
  one line per controller (`_curves`);
* distributions per controller: every run's value and the mean with a 95 % confidence interval
  (Student t) for the main metrics;
* sensitivity functions (60)-(61) and Nyquist plots of the slow loop (52) of the paper-1
  controllers used (via `controller.analysis.plots`); Nyquist plots of ``C M G_p`` for paper 2.
"""

from __future__ import annotations

import html
import io
import json
import logging
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from campaigns.errors import CampaignError
from campaigns.store import ResultsStore
from cosim.recording import atomic_write

logger = logging.getLogger(__name__)

#: Response figures: at most this many runs per figure and this many figures (scenarios).
MAX_RESPONSES = 8
MAX_RESPONSE_GROUPS = 6
METRICS_2DOF = ("ss_tip_error_rad", "ramp_end_error_phi1_rad", "iae", "overshoot_percent", "damping_ratio",
                "residual_vibration_rad", "hf_u_hat1", "rms_q1_V")
#: Preferred axes of the robustness maps (the first two swept ones are used).
MAP_AXES = ("p.offset", "p.ramp_slope", "p.noise_sigma", "p.m_t", "p.kappa", "p.p", "p.env_K", "p.env_v")
METRICS_1DOF = ("ss_force_error_Nm", "contact_detection_delay_s", "iae", "force_overshoot_percent", "rms_q_V")
#: Row columns the report reads besides the parameters and the metrics.
REPORT_COLUMNS = ("index", "repeat", "status", "failure", "error", "series_bytes")


def _pyplot() -> Any:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt


def _num(v: Any) -> float:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


def swept_parameters(rows: list[dict[str, Any]]) -> list[str]:
    """``p.*`` columns (without controller and seed) that take more than one value."""
    keys = sorted({k for r in rows for k in r if k.startswith("p.") and k not in ("p.controller", "p.seed")})
    return [k for k in keys if len({repr(r.get(k)) for r in rows}) > 1]


def numeric_swept_parameters(rows: list[dict[str, Any]]) -> list[str]:
    """The `swept_parameters` whose values are numbers in every row (map and curve axes)."""
    return [k for k in swept_parameters(rows) if all(not math.isnan(_num(r.get(k))) for r in rows)]


def by_controller(rows: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Rows grouped by ``p.controller`` (in order of appearance)."""
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        groups[str(r.get("p.controller"))].append(r)
    return groups


def mean_ci(values: list[float], level: float = 0.95) -> tuple[float, float, float]:
    """Mean and the two-sided Student-t confidence interval ``(mean, low, high)`` (NaNs dropped)."""
    x = np.array([v for v in values if not math.isnan(v)], dtype=float)
    if x.size == 0:
        return math.nan, math.nan, math.nan
    m = float(np.mean(x))
    if x.size == 1:
        return m, m, m
    from scipy import stats  # noqa: PLC0415

    half = float(stats.t.ppf(0.5 + level / 2, x.size - 1) * np.std(x, ddof=1) / math.sqrt(x.size))
    return m, m - half, m + half


def response_groups(rows: list[dict[str, Any]]) -> list[tuple[str, list[dict[str, Any]]]]:
    """Runs to draw together: one group per combination of the swept parameters other than the
    controller (first repeat only), so that each figure compares the controllers on one scenario
    as the paper's figures do. At most `MAX_RESPONSE_GROUPS` groups of `MAX_RESPONSES` runs."""
    first = [r for r in rows if r.get("repeat", 0) == 0] or rows
    keys = swept_parameters(first)
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in first:
        groups.setdefault(tuple(repr(r.get(k)) for k in keys), []).append(r)
    out = []
    for values, members in list(groups.items())[:MAX_RESPONSE_GROUPS]:
        title = ", ".join(f"{k[2:]} = {v}" for k, v in zip(keys, values))
        out.append((title, members[:MAX_RESPONSES]))
    return out


def _responses(store: ResultsStore, rows: list[dict[str, Any]], out: Path) -> list[tuple[str, Path]]:
    saved = [r for r in rows if (r.get("series_bytes") or 0) > 0
             or ("series_bytes" not in r and store.has_series(r["run_id"]))]
    groups = response_groups(saved)
    figs: list[tuple[str, Path]] = []
    for k, (title, members) in enumerate(groups):
        suffix = f"_{k + 1}" if len(groups) > 1 else ""
        figs += _response_figures(store, members, out, title, suffix)
    return figs


def _response_figures(store: ResultsStore, picked: list[dict[str, Any]], out: Path, scenario: str,
                      suffix: str) -> list[tuple[str, Path]]:
    plt = _pyplot()
    robot = picked[0].get("p.robot")
    runs = [(r, store.load_series(r["run_id"])) for r in picked]
    figs = []
    label = lambda r: f"{r.get('p.controller')} [{r['run_id'][:6]}]"  # noqa: E731
    where = f" -- {scenario}" if scenario else ""
    if robot == "2dof":
        fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 8))
        for r, res in runs:
            axes[0].plot(res.time, res["plant.phi1"], label=label(r))
            axes[1].plot(res.time, res["plant.phi2"], label=label(r))
            if "law.u_hat1" in res.columns:
                axes[2].plot(res.time, res["law.u_hat1"], lw=0.6, label=label(r))
        r0 = runs[0][1]
        for ax, col in ((axes[0], "law.phi1_ref"), (axes[1], "law.phi2_ref")):
            if col in r0.columns:
                ax.plot(r0.time, r0[col], "k--", lw=0.8, label="reference")
        for ax, name in zip(axes, ("phi1 [rad]", "phi2 [rad]", "u_hat1")):
            ax.set_ylabel(name)
            ax.grid(True, lw=0.3)
        axes[0].legend(fontsize=7, loc="best")
        axes[-1].set_xlabel("t [s]")
        caption = "Tip response (paper 1 Figs. 7, 10, 11)" + where
        axes[0].set_title(caption, fontsize=9)
        figs.append((caption, _save(fig, out / f"response_tip{suffix}.png")))
        fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
        for r, res in runs:
            axes[0].plot(res.time, res["port.q1"], lw=0.6, label=label(r))
            if "law.u_hat1" in res.columns:
                axes[1].plot(res.time, res["law.u_hat1"], lw=0.6, label=label(r))
        axes[0].set_ylabel("q1 [V]")
        axes[1].set_ylabel("u_hat1")
        axes[1].set_xlabel("t [s]")
        axes[0].legend(fontsize=7)
        caption = "Control and command signals (paper 1 Fig. 13)" + where
        axes[0].set_title(caption, fontsize=9)
        figs.append((caption, _save(fig, out / f"response_commands{suffix}.png")))
    else:
        fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
        for r, res in runs:
            lab = f"{label(r)} env={r.get('p.env_enabled', True)} ref={r.get('p.torque_ref', '')}"
            axes[0].plot(res.time, res["plant.theta_l"], label=lab)
            axes[1].plot(res.time, res["plant.Gamma_c"], label=lab)
        axes[0].set_ylabel("theta_l [rad]")
        axes[1].set_ylabel("Gamma_c [N m]")
        axes[1].set_xlabel("t [s]")
        axes[0].legend(fontsize=7)
        caption = "Tip angle and coupling torque (paper 2 Figs. 13-15)" + where
        axes[0].set_title(caption, fontsize=9)
        figs.append((caption, _save(fig, out / f"response_force{suffix}.png")))
    return figs


def _save(fig: Any, path: Path) -> Path:
    """Save ``fig`` as PNG all or nothing (a kill never leaves a truncated picture)."""
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=100, format="png")
    _pyplot().close(fig)
    atomic_write(path, lambda f: f.write(buf.getvalue()), binary=True)
    return path


def panel_limits(grid: np.ndarray) -> tuple[float, float]:
    """Colour limits of one map panel: its own finite range (0 at the bottom for non-negative
    metrics), so that a controller whose values are 100x smaller than another's still shows its
    structure; each panel has its own colour bar."""
    finite = grid[np.isfinite(grid)]
    if finite.size == 0:
        return 0.0, 1.0
    lo, hi = float(finite.min()), float(finite.max())
    if lo >= 0.0:
        lo = 0.0
    if hi <= lo:
        hi = lo + (abs(lo) or 1.0) * 1e-3 + 1e-300
    return lo, hi


def _maps(rows: list[dict[str, Any]], out: Path, metric: str) -> list[tuple[str, Path]]:
    swept = numeric_swept_parameters(rows)
    if len(swept) < 2:
        return []
    swept.sort(key=lambda k: MAP_AXES.index(k) if k in MAP_AXES else len(MAP_AXES))
    px, py = swept[0], swept[1]
    by_ctrl = by_controller(rows)
    plt = _pyplot()
    n = len(by_ctrl)
    cols = min(4, n)
    nrows = math.ceil(n / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.6 * cols, 3.2 * nrows), squeeze=False)
    xs = sorted({_num(r[px]) for r in rows})
    ys = sorted({_num(r[py]) for r in rows})
    for ax, (name, rs) in zip(axes.flat, sorted(by_ctrl.items())):
        grid = np.full((len(ys), len(xs)), np.nan)
        acc: dict[tuple[int, int], list[float]] = defaultdict(list)
        for r in rs:
            v = _num(r.get(metric)) if r.get("status") == "ok" else math.nan
            acc[(ys.index(_num(r[py])), xs.index(_num(r[px])))].append(v)
        for (i, j), vals in acc.items():
            good = [v for v in vals if not math.isnan(v)]
            grid[i, j] = np.mean(good) if good else np.nan
        vmin, vmax = panel_limits(grid)
        im = ax.imshow(grid, origin="lower", aspect="auto", vmin=vmin, vmax=vmax, cmap="viridis")
        if grid.size <= 64:
            for (i, j), v in np.ndenumerate(grid):
                if not np.isnan(v):
                    ax.text(j, i, f"{v:.2g}", ha="center", va="center", fontsize=6,
                            color="w" if v < vmin + 0.5 * (vmax - vmin) else "k")
        ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs], fontsize=7)
        ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys], fontsize=7)
        ax.set_xlabel(px[2:])
        ax.set_ylabel(py[2:])
        ax.set_title(name, fontsize=9)
        fig.colorbar(im, ax=ax, fraction=0.046)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle(f"{metric} (colour scale per panel; white: diverged/failed; other swept parameters averaged)",
                 fontsize=9)
    return [(f"Robustness map of {metric} over {px[2:]} x {py[2:]}", _save(fig, out / f"map_{metric}.png"))]


def _curves(rows: list[dict[str, Any]], out: Path, metrics: tuple[str, ...]) -> list[tuple[str, Path]]:
    """With exactly one numeric swept parameter: each metric against it, one line per controller
    (mean over the other swept values and the repeats; diverged/failed runs left out)."""
    swept = numeric_swept_parameters(rows)
    if len(swept) != 1:
        return []
    px = swept[0]
    xs = sorted({_num(r[px]) for r in rows})
    metrics = tuple(m for m in metrics if any(not math.isnan(_num(r.get(m))) for r in rows))
    if not metrics:
        return []
    by_ctrl = by_controller(rows)
    plt = _pyplot()
    cols = min(4, len(metrics))
    nrows = math.ceil(len(metrics) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.6 * cols, 3.0 * nrows), squeeze=False)
    for ax, metric in zip(axes.flat, metrics):
        for name, rs in sorted(by_ctrl.items()):
            ys = []
            for x in xs:
                vals = [_num(r.get(metric)) for r in rs if _num(r[px]) == x and r.get("status") == "ok"]
                vals = [v for v in vals if not math.isnan(v)]
                ys.append(float(np.mean(vals)) if vals else math.nan)
            ax.plot(xs, ys, "o-", ms=3, lw=1, label=name)
        ax.set_xlabel(px[2:], fontsize=8)
        ax.set_ylabel(metric, fontsize=8)
        ax.grid(True, lw=0.3)
    for ax in list(axes.flat)[len(metrics):]:
        ax.axis("off")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"Metrics against {px[2:]} (mean over repeats)", fontsize=9)
    return [(f"Metrics against {px[2:]}, per controller", _save(fig, out / f"curves_{px[2:]}.png"))]


def _distributions(rows: list[dict[str, Any]], out: Path, metrics: tuple[str, ...]) -> tuple[list, str]:
    by_ctrl = by_controller(rows)
    names = sorted(by_ctrl)
    metrics = tuple(m for m in metrics if any(not math.isnan(_num(r.get(m))) for r in rows))
    if not metrics:
        return [], ""
    plt = _pyplot()
    fig, axes = plt.subplots(len(metrics), 1, figsize=(max(6, 1.2 * len(names) + 2), 2.3 * len(metrics)),
                             squeeze=False)
    table = ["<table><tr><th>controller</th>" + "".join(f"<th>{html.escape(m)} mean [95% CI]</th>"
                                                         for m in metrics) + "</tr>"]
    cis = {}
    for ax, m in zip(axes[:, 0], metrics):
        for i, name in enumerate(names):
            vals = [_num(r.get(m)) for r in by_ctrl[name] if r.get("status") == "ok"]
            ax.plot(np.full(len(vals), i) + np.linspace(-0.15, 0.15, len(vals)), vals, ".", alpha=0.5)
            mean, lo, hi = mean_ci(vals)
            cis[(name, m)] = (mean, lo, hi)
            if not math.isnan(mean):
                ax.errorbar([i + 0.3], [mean], yerr=[[mean - lo], [hi - mean]], fmt="ks", ms=4, capsize=3)
        ax.set_xticks(range(len(names)), names, fontsize=8)
        ax.set_ylabel(m, fontsize=8)
        ax.grid(True, lw=0.3)
    axes[0, 0].set_title("Per-controller distributions (dots: runs; squares: mean with 95 % CI)", fontsize=9)
    for name in names:
        cells = "".join(f"<td>{cis[(name, m)][0]:.3g} [{cis[(name, m)][1]:.3g}, {cis[(name, m)][2]:.3g}]</td>"
                        for m in metrics)
        table.append(f"<tr><td>{html.escape(name)}</td>{cells}</tr>")
    table.append("</table>")
    return [("Distributions per controller", _save(fig, out / "distributions.png"))], "\n".join(table)


def _frequency(rows: list[dict[str, Any]], out: Path) -> list[tuple[str, Path]]:
    from controller.analysis.frequency import frequency_data, slow_loop  # noqa: PLC0415
    from controller.analysis.plots import plot_nyquist, plot_sensitivities  # noqa: PLC0415
    from controller.analysis.sensitivity import sensitivities  # noqa: PLC0415
    from controller.laws.robots import Robot2Dof  # noqa: PLC0415

    from campaigns.verdicts import force_design, outer_design  # noqa: PLC0415

    robot = rows[0].get("p.robot")
    designs: dict[str, Any] = {}
    for r in rows:
        law = tuple(sorted((k[len("p.law."):], v) for k, v in r.items() if k.startswith("p.law.")))
        if "p.p" in r:
            law = tuple(sorted(dict(law, p=r["p.p"]).items()))
        name = str(r.get("p.controller"))
        key = f"{name}{'' if not law else ' ' + str(dict(law))}"
        if key in designs or len(designs) >= 8:
            continue
        try:
            if robot == "2dof":
                d = outer_design(name, law, float(r.get("p.phi2_star", math.pi / 8)))
            else:
                d = force_design(name, law)
        except Exception as exc:  # noqa: BLE001
            logger.warning("no frequency plots for %s: %s", key, exc)
            continue
        if d is not None:
            designs[key] = d
    if not designs:
        return []
    w = np.logspace(-1, 3, 1500)
    figs = []
    if robot == "2dof":
        rb = Robot2Dof()
        nyq = [frequency_data(slow_loop(d.c_prime, d.w2, d.eps), w, k) for k, d in designs.items()]
        sens = [(k, sensitivities(d.c_prime, d.w2, w, Ka=rb.Ka, Kg=rb.Kg, phi20=d.phi20)) for k, d in designs.items()]
        figs.append(("Sensitivity functions (paper 1 (60)-(61), Fig. 8)",
                     plot_sensitivities(sens, out / "sensitivities.png", "Sensitivity functions")))
        figs.append(("Nyquist plot of the slow loop (52)",
                     plot_nyquist(nyq, out / "nyquist.png", "Nyquist: C'(s) / ((s^2 + w^2)(1 + eps s)^2)")))
    else:
        nyq = []
        for k, (d, model, eps) in designs.items():
            c = d.c_prime_ideal
            for K, v, tag in ((0.0, 0.0, "free"), (8.48, 0.18, "K=8.48")):
                g = model.plant(K, v)
                nyq.append(frequency_data(lambda s, c=c, g=g: c(s) / (1 + eps * s) ** 2 * g(s), w, f"{k} {tag}"))
        figs.append(("Nyquist plot of C M G_p (paper 2)", plot_nyquist(nyq, out / "nyquist.png", "Nyquist: C M G_p")))
    return figs


def write_report(results: str | Path, out_dir: str | Path | None = None) -> Path:
    """Write the PNG plots and ``report.html`` for a results folder; returns the HTML path.

    Raises
    ------
    CampaignError
        ``results`` is not a campaign results folder or has no finished runs.
    """
    store = ResultsStore(results)
    rows = store.rows(columns=REPORT_COLUMNS + METRICS_2DOF + METRICS_1DOF, prefixes=("p.",))
    if not rows:
        raise CampaignError(f"{results} has no finished runs to report on; run the campaign first")
    if out_dir is None and store.folder is None:
        raise CampaignError(f"the report of a store URL ({results}) needs --out DIR (a local folder)")
    out = Path(out_dir) if out_dir else store.folder / "report"
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(".*.tmp"):          # temp files of a killed report: never read
        try:
            stale.unlink()
        except OSError:
            pass
    robot = rows[0].get("p.robot")
    metrics = METRICS_2DOF if robot == "2dof" else METRICS_1DOF
    ok = [r for r in rows if r.get("status") == "ok"]
    sections: list[tuple[str, list[tuple[str, Path]], str]] = []
    sections.append(("Responses", _responses(store, ok or rows, out), ""))
    maps = _maps(rows, out, metrics[0]) + (_maps(rows, out, metrics[1]) if robot == "2dof" else [])
    sections.append(("Robustness maps", maps + _curves(rows, out, metrics), ""))
    dist, table = _distributions(rows, out, metrics)
    sections.append(("Distributions", dist, table))
    try:
        freq = _frequency(rows, out)
    except Exception as exc:  # noqa: BLE001 (analysis plots are optional)
        logger.warning("frequency plots skipped: %s", exc)
        freq = []
    sections.append(("Sensitivity and Nyquist plots of the controllers", freq, ""))
    try:
        name = json.loads(store.location.read_bytes("campaign.json"))["spec"]["campaign"]["name"]
    except (CampaignError, ValueError, KeyError):
        name = Path(str(store.location)).name
    n_fail = sum(r.get("status") == "failed" for r in rows)
    n_div = sum(r.get("status") == "diverged" for r in rows)
    parts = [f"<html><head><meta charset='utf-8'><title>Campaign report {html.escape(str(name))}</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}"
             "td,th{border:1px solid #ccc;padding:2px 6px;font-size:12px}</style></head><body>",
             f"<h1>Campaign report: {html.escape(str(name))}</h1><p>{html.escape(str(store.location))}</p>",
             f"<p>{len(rows)} runs: {len(rows) - n_fail - n_div} ok, {n_div} diverged, {n_fail} failed. "
             f"Swept: {html.escape(', '.join(k[2:] for k in swept_parameters(rows)) or 'nothing')}.</p>"]
    if store.location.exists("summary.txt"):
        text = store.location.read_bytes("summary.txt").decode()
        parts.append(f"<h2>Comparison with the paper</h2><pre>{html.escape(text)}</pre>")
    for title, figs, extra in sections:
        if not figs and not extra:
            continue
        parts.append(f"<h2>{html.escape(title)}</h2>")
        for caption, path in figs:
            parts.append(f"<figure><img src='{html.escape(path.name)}' style='max-width:100%'>"
                         f"<figcaption>{html.escape(caption)}</figcaption></figure>")
        if extra:
            parts.append(extra)
    failed = [r for r in rows if r.get("status") != "ok"]
    if failed:
        parts.append("<h2>Runs not ok</h2><table><tr><th>run</th><th>controller</th><th>status</th><th>error</th></tr>")
        for r in failed[:200]:
            parts.append(f"<tr><td>{r['run_id']}</td><td>{html.escape(str(r.get('p.controller')))}</td>"
                         f"<td>{r.get('status')}</td><td>{html.escape(str(r.get('error', ''))[:300])}</td></tr>")
        parts.append("</table>")
    parts.append("</body></html>")
    page = out / "report.html"
    atomic_write(page, lambda f: f.write("\n".join(parts)), binary=False)
    logger.info("wrote %s", page)
    return page
