"""Figures of a gain schedule (matplotlib, Agg backend). Computing never draws; this only draws."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_schedule(schedule, path: Path) -> Path:
    """Gains and nominal inputs against time, written to a PNG file."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = schedule.t
    k = schedule.K
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    ax = axes[0]
    blocks = {"position": slice(0, 3), "velocity": slice(3, 6), "attitude (q)": slice(6, 10)}
    rows = ["tau", "wx", "wy", "wz"]
    for r, row in enumerate(rows):
        for name, sl in blocks.items():
            ax.plot(t, np.linalg.norm(k[:, r, sl], axis=1), label=f"{row} <- {name}", lw=1)
    ax.set_ylabel("||K row block||")
    ax.set_title(
        f"gain schedule: {schedule.meta.get('mission', '')} "
        f"(alpha = {schedule.meta.get('alpha')}, beta = {schedule.meta.get('beta')})"
    )
    ax.legend(fontsize=7, ncol=4)
    ax.grid(alpha=0.3)
    axes[1].plot(t, schedule.u_nom[:, 0], color="k")
    axes[1].set_ylabel("tau* (m/s^2)")
    axes[1].grid(alpha=0.3)
    for i, lab in enumerate(["wx*", "wy*", "wz*"]):
        axes[2].plot(t, schedule.u_nom[:, 1 + i], label=lab)
    axes[2].set_ylabel("body rate* (rad/s)")
    axes[2].set_xlabel("t (s)")
    axes[2].legend()
    axes[2].grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
