"""Figures of a gain schedule (matplotlib, Agg backend). Computing never draws; this only draws.

:func:`plot_schedule` (``gameflight plan --plot``): the feedback gains of ``u = -K e`` as one
panel per (input, state block), each in its own unit, and the nominal inputs below.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gameflight.report import format_beta, pyplot

__all__ = ["plot_schedule", "schedule_figure", "gain_panels"]

#: the state blocks of e (and of an augmented schedule's extra states): (name, unit of the error)
_BLOCKS_PAPER = (("position", slice(0, 3), "m"), ("velocity", slice(3, 6), "m/s"), ("attitude q", slice(6, 10), "1"))
#: unit of a gain input/state, written out: K maps the error (unit e) to the input (unit u)
_GAIN_UNITS = {
    ("m/s^2", "m"): "1/s^2",
    ("m/s^2", "m/s"): "1/s",
    ("m/s^2", "1"): "m/s^2",
    ("m/s^2", "m s"): "1/s^3",
    ("m/s^2", "rad/s"): "m/(s rad)",
    ("rad/s", "m"): "rad/(m s)",
    ("rad/s", "m/s"): "rad/m",
    ("rad/s", "1"): "rad/s",
    ("rad/s", "m s"): "rad/(m s^2)",
    ("rad/s", "rad/s"): "1",
}
_AXIS_COLOURS = ("C0", "C1", "C2")  #: x, y, z: the same colour for the same axis in every panel
_AXIS_STYLES = ("-", "--", ":")  #: and line style (x and y gains often coincide: y dashed over x stays visible)


def gain_panels(schedule) -> list[tuple[str, slice, str]]:
    """The state blocks of the schedule's gains: (name, columns of K, unit of that error), paper's then extra."""
    blocks = list(_BLOCKS_PAPER)
    aug = getattr(schedule, "augmentation", None)
    if aug is not None and aug.xi_slice is not None:
        blocks.append(("integral xi", aug.xi_slice, "m s"))
    if aug is not None and aug.omega_slice is not None:
        blocks.append(("lagged body rate", aug.omega_slice, "rad/s"))
    return blocks


def plot_schedule(schedule, path: Path) -> Path:
    """:func:`schedule_figure` written to a PNG file."""
    plt = pyplot()

    fig = schedule_figure(schedule)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def schedule_figure(schedule):
    """Gains (2 rows: thrust and body rates, one column per state block) and nominal inputs: a Figure.

    A panel plots the norm of the gain block from that state block to that input: ``||K[tau, block]||``
    for thrust, ``||K[w_i, block]||`` for each body axis i (x, y, z in the same colours everywhere),
    with the block's unit on its axis (``u = -K e``: thrust in m/s^2, body rates in rad/s).
    """
    plt = pyplot()

    t = schedule.t
    k = schedule.K
    blocks = gain_panels(schedule)
    ncol = len(blocks)
    fig = plt.figure(figsize=(3.6 * ncol + 1.0, 9.5))
    grid = fig.add_gridspec(3, ncol * 2, height_ratios=(1.0, 1.0, 1.0))
    first = None
    for c, (name, cols, e_unit) in enumerate(blocks):
        for r, (u_name, u_unit) in enumerate((("thrust tau", "m/s^2"), ("body rates w", "rad/s"))):
            ax = fig.add_subplot(grid[r, 2 * c : 2 * c + 2], sharex=first)
            first = first or ax
            if r == 0:
                ax.plot(t, np.linalg.norm(k[:, 0, cols], axis=1), color="k", lw=1.2, label="tau")
                ax.set_title(f"from {name} error ({e_unit})", fontsize=9)
            else:
                for i, axis in enumerate("xyz"):
                    ax.plot(
                        t,
                        np.linalg.norm(k[:, 1 + i, cols], axis=1),
                        color=_AXIS_COLOURS[i],
                        ls=_AXIS_STYLES[i],
                        lw=1.4,
                        label=f"w{axis}",
                    )
            ax.set_ylabel(
                f"||K|| to {u_name} ({_GAIN_UNITS.get((u_unit, e_unit), f'({u_unit})/({e_unit})')})", fontsize=8
            )
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            if c == ncol - 1:
                ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    ax_tau = fig.add_subplot(grid[2, :ncol], sharex=first)
    ax_tau.plot(t, schedule.u_nom[:, 0], color="k", lw=1.2)
    ax_tau.set_ylabel("nominal thrust tau* (m/s^2)", fontsize=8)
    ax_tau.set_xlabel("t (s)")
    ax_tau.grid(alpha=0.3)
    ax_w = fig.add_subplot(grid[2, ncol:], sharex=first)
    for i, axis in enumerate("xyz"):
        ax_w.plot(t, schedule.u_nom[:, 1 + i], color=_AXIS_COLOURS[i], lw=1.2, label=f"w{axis}*")
    ax_w.set_ylabel("nominal body rates w* (rad/s)", fontsize=8)
    ax_w.set_xlabel("t (s)")
    ax_w.grid(alpha=0.3)
    ax_w.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    for ax in (ax_tau, ax_w):
        ax.tick_params(labelsize=7)
    meta = schedule.meta
    beta = meta.get("beta")
    fig.suptitle(
        f"gain schedule: {meta.get('mission', '')} (alpha = {meta.get('alpha')}, "
        f"beta = {format_beta(beta) if beta is not None else None}); u = -K e, norms of K's blocks",
        fontsize=10,
    )
    fig.tight_layout()
    return fig
