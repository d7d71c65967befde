"""Plots of the analysis data (matplotlib with the Agg backend; only used by ``flexlink design --plot``)."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from controller.analysis.frequency import FrequencyData
from controller.analysis.sensitivity import Sensitivities

logger = logging.getLogger(__name__)


def _pyplot():  # imported lazily so that the analysis never needs matplotlib
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(plt, fig, path: Path) -> Path:
    """Lay out, write ``path`` (PNG), close the figure."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    logger.info("wrote %s", path)
    return path


def plot_bode(data: Sequence[FrequencyData], path: Path, title: str = "") -> Path:
    """Bode magnitude/phase of one or more responses, written to ``path`` (PNG)."""
    plt = _pyplot()
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    for d in data:
        ax_m.semilogx(d.w, d.magnitude_db, label=d.label)
        ax_p.semilogx(d.w, d.phase_deg, label=d.label)
    ax_m.axhline(0.0, color="k", lw=0.5)
    ax_p.axhline(-180.0, color="k", lw=0.5)
    ax_m.set_ylabel("magnitude [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [rad/s]")
    ax_m.legend(loc="best")
    ax_m.set_title(title)
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", lw=0.3)
    return _save(plt, fig, path)


def plot_nyquist(data: Sequence[FrequencyData], path: Path, title: str = "", limit: float = 3.0) -> Path:
    """First path (0 < w < inf) of the Nyquist plot around -1 (paper 1 Fig. 4)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 6))
    for d in data:
        v = d.value
        keep = np.abs(v) < 10 * limit
        ax.plot(v.real[keep], v.imag[keep], label=d.label)
    ax.plot([-1.0], [0.0], "r+", ms=12)
    ax.add_patch(plt.Circle((0, 0), 1.0, fill=False, ls=":", lw=0.6))
    ax.set_xlim(-limit, limit)
    ax.set_ylim(-limit, limit)
    ax.set_aspect("equal")
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best")
    ax.set_title(title)
    return _save(plt, fig, path)


def plot_sensitivities(sens: Sequence[tuple[str, Sensitivities]], path: Path, title: str = "") -> Path:
    """``|S_phi|`` and ``|S_u1|`` (paper 1 Fig. 8)."""
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    for label, s in sens:
        a1.semilogx(s.w, s.magnitude_db("s_phi"), label=label)
        a2.semilogx(s.w, s.magnitude_db("s_u1"), label=label)
    a1.set_ylabel("|S_phi| [dB]")
    a2.set_ylabel("|S_u1| [dB]")
    a2.set_xlabel("frequency [rad/s]")
    a1.legend(loc="best")
    a1.set_title(title)
    for ax in (a1, a2):
        ax.grid(True, which="both", lw=0.3)
    return _save(plt, fig, path)


def plot_region(K_grid: np.ndarray, v_grid: np.ndarray, ok: np.ndarray, points: Sequence[tuple[float, float]],
                path: Path, title: str = "Quadratically stable region") -> Path:
    """Paper 2 Fig. 8: boxes ``[0, K] x [0, v]`` that pass, with the impedances marked."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 5))
    ax.pcolormesh(K_grid, v_grid, ok.T.astype(float), shading="nearest", cmap="Greens", vmin=0, vmax=1.5)
    if points:
        ax.plot([p[0] for p in points], [p[1] for p in points], "ko", ms=4, label="Table 3 + free motion")
        ax.legend(loc="best")
    ax.set_xlabel("K [N/m]")
    ax.set_ylabel("v [N s/m]")
    ax.set_title(title)
    return _save(plt, fig, path)
