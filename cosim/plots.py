"""Plots of recorded runs (PNG files; matplotlib with the Agg backend, no display needed)."""

from __future__ import annotations

import logging
from pathlib import Path

from cosim.recording import RunResult, atomic_write

logger = logging.getLogger(__name__)

#: Panels tried in this order: (title, y label, columns); a panel is drawn when a column exists.
PANELS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("Tip angles", "rad", ("plant.phi1", "plant.phi2", "plant.theta_l")),
    ("Motor angles", "rad", ("plant.theta1", "plant.theta2", "plant.theta_m")),
    ("Strain-gauge torques", "N m", ("sg1.Gamma_meas", "sg2.Gamma_meas", "sg.Gamma_meas", "plant.Gamma_c")),
    ("Sensor disturbance", "rad", ("sg1.d_tip", "sg2.d_tip", "sg.d_tip")),
    ("Contact force", "N", ("plant.F_contact",)),
)


def plot_run(result: RunResult, path: str | Path, columns: list[str] | None = None) -> Path:
    """Draw the main signals of a run into one PNG.

    Parameters
    ----------
    result : RunResult
    path : path
        Output ``.png`` file.
    columns : list of str, optional
        Plot exactly these columns (one panel each) instead of the default panels.

    Returns
    -------
    pathlib.Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if columns is not None:
        panels = [(c, "", (c,)) for c in columns]
    else:
        panels = [p for p in PANELS if any(c in result.columns for c in p[2])]
        commands = tuple(c for c in result.columns if c.startswith("port."))
        if commands:
            panels.append(("Controller commands", "V", commands))
        if not panels:
            panels = [(c, "", (c,)) for c in result.columns[:6]]
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.2 * len(panels) + 0.6), sharex=True, squeeze=False)
    for ax, (title, unit, cols) in zip(axes[:, 0], panels):
        for c in cols:
            if c in result.columns:
                ax.plot(result.time, result[c], label=c, lw=1.0)
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(unit)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[-1, 0].set_xlabel("time [s]")
    name = result.metadata.get("system", "")
    status = "" if result.complete else " (stopped early)"
    fig.suptitle(f"{name}{status}", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    atomic_write(path, lambda f: fig.savefig(f, dpi=110, format="png"), binary=True)
    plt.close(fig)
    logger.info("plot written to %s", path)
    return path
