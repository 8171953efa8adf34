"""Rig against twin: the three angles with their references, and the four voltages of each (matplotlib)."""

from __future__ import annotations

from pathlib import Path


from ..files import save_figure
from .comparison import AXES, Comparison

RIG_COLOR, TWIN_COLOR, REFERENCE_COLOR = "#1f5fbf", "#e0601a", "#444444"


def draw(c: Comparison, band=None):
    """The figure; ``band`` (a :class:`hover_twin.band.Band`) shades the twin's 95 % band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = c.difference_deg.shape[0]
    t = c.time_s
    fig, axes = plt.subplots(5, 1, figsize=(10, 11), sharex=True, constrained_layout=True)
    for i, axis in enumerate(AXES):
        ax = axes[i]
        ax.plot(t, c.log.desired_deg[:n, i], color=REFERENCE_COLOR, lw=0.8, ls="--", label="reference")
        ax.plot(t, c.log.angles_deg[:n, i], color=RIG_COLOR, lw=1.2, label="rig")
        ax.plot(t, c.twin.euler_meas_deg[:n, i], color=TWIN_COLOR, lw=1.2, label="twin")
        if band is not None:
            m = min(n, band.time_s.size)
            ax.fill_between(t[:m], band.lo_deg[:m, i], band.hi_deg[:m, i], color=TWIN_COLOR, alpha=0.25, lw=0, label=f"twin, 95 % band ({band.members})")
        ax.set_ylabel(f"{axis} [deg]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right", ncols=4 if band is not None else 3, fontsize=8)
    for ax, volts, who in ((axes[3], c.log.voltage_V[:n], "rig"), (axes[4], c.twin.voltage_V[:n], "twin")):
        for j in range(4):
            ax.plot(t, volts[:, j], lw=0.7, label=f"V{j + 1}")
        ax.set_ylabel(f"{who} voltage [V]")
        ax.grid(alpha=0.3)
    axes[3].legend(loc="upper right", ncols=4, fontsize=8)
    axes[4].set_xlabel("time [s]")
    if c.from_s > 0:
        for ax in axes:
            ax.axvline(c.from_s, color="k", lw=0.8, alpha=0.5)
        axes[0].annotate("held out", (c.from_s, 1.0), xycoords=("data", "axes fraction"), xytext=(4, -12), textcoords="offset points", fontsize=8)
    rms = c.rms_deg(c.from_s > 0)
    fig.suptitle(
        f"{c.log.path.name}: rig against twin ({c.config.controller.name}); RMS roll / pitch / yaw "
        + " / ".join(f"{v:.2f}" for v in rms)
        + (f" deg from {c.from_s:g} s" if c.from_s > 0 else " deg"),
        fontsize=10,
    )
    return fig


def write_figure(c: Comparison, path: Path, flag: str = "figure", band=None) -> None:
    import matplotlib.pyplot as plt

    fig = draw(c, band)
    try:
        save_figure(fig, path, flag, dpi=100)
    finally:
        plt.close(fig)
