"""Figures of a Monte Carlo campaign (matplotlib, Agg). Drawing only: every number comes computed
(:mod:`gameflight.sim.campaign`).

- :func:`plot_error_cdf`: the empirical CDF of the max position error, one curve per controller;
- :func:`plot_error_vs_parameters`: the median max error against each drawn quantity, in equal-count bins
  (which uncertainty hurts), one line per controller;
- :func:`plot_outcomes`: the outcome counts per controller, stacked.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from gameflight.report import pyplot

__all__ = [
    "plot_error_cdf",
    "plot_error_vs_parameters",
    "plot_outcomes",
    "error_vs_parameters_figure",
    "outcomes_figure",
]

#: the largest error drawn (m): a flight not flown to its end (an infinite error) is drawn here
_CAP_M = 10.0


def _plt():
    return pyplot()


def _save(fig, plt, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_error_cdf(
    cdfs: Mapping[str, tuple[np.ndarray, np.ndarray]], path: str | Path, *, tracked_m: float, title: str = ""
) -> Path:
    """``cdfs[label] = (sorted max errors m, cumulative fraction)``; a dashed line at the ``tracked`` bound."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for i, (label, (err, frac)) in enumerate(cdfs.items()):
        ax.step(np.clip(np.maximum(err, 1e-5), None, _CAP_M), frac, where="post", color=f"C{i}", label=label)
    ax.axvline(tracked_m, color="k", ls="--", lw=0.8, label=f"tracked: {tracked_m * 100:g} cm")
    ax.set_xscale("log")
    ax.set_xlabel("max position error in the window (m)")
    ax.set_ylabel("fraction of flights")
    ax.set_ylim(0, 1.01)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, plt, Path(path))


def plot_error_vs_parameters(
    series: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]],
    units: Mapping[str, str],
    path: str | Path,
    *,
    tracked_m: float,
    title: str = "",
) -> Path:
    """``series[quantity][label] = (bin centres, median max error m)``: one panel per drawn quantity, one line
    per controller (which uncertainty hurts: a line that climbs)."""
    plt = _plt()
    return _save(error_vs_parameters_figure(series, units, tracked_m=tracked_m, title=title), plt, Path(path))


def error_vs_parameters_figure(series, units, *, tracked_m: float, title: str = ""):
    """The figure of :func:`plot_error_vs_parameters` (laid out; the caller saves and closes it)."""
    from matplotlib.ticker import MaxNLocator, NullFormatter

    plt = _plt()
    keys = list(series)
    ncol = min(4, max(1, len(keys)))
    nrow = max(1, -(-len(keys) // ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 2.8 * nrow), squeeze=False)
    for ax in axes.flat[len(keys) :]:
        ax.set_visible(False)
    for ax, key in zip(axes.flat, keys):
        for i, (label, (x, err)) in enumerate(series[key].items()):
            ax.plot(x, np.clip(np.maximum(err, 1e-5), None, _CAP_M), "o-", ms=3, lw=1, color=f"C{i}", label=label)
        ax.axhline(tracked_m, color="k", ls="--", lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel(f"{key} ({units.get(key, '')})", fontsize=8)
        ax.set_ylabel("median max error (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.xaxis.set_major_locator(MaxNLocator(nbins=4))  # a 3.6-inch panel: long numbers side by side collide
        ax.yaxis.set_minor_formatter(NullFormatter())  # less than a decade: matplotlib labels minor ticks, crowded
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle(title + " (median over equal-count bins of each drawn quantity)", fontsize=9)
    fig.tight_layout()
    if keys:  # under the panels, in a band of its own: never over a panel's data or ticks
        handles, labels = axes.flat[0].get_legend_handles_labels()
        ncol_legend = min(4, max(1, len(labels)))
        band_in = 0.15 + 0.2 * -(-len(labels) // ncol_legend)  # its rows of 8 pt text, in inches
        fig.subplots_adjust(bottom=fig.subplotpars.bottom + band_in / fig.get_figheight())
        fig.legend(handles, labels, loc="lower center", fontsize=8, ncol=ncol_legend, frameon=False)
    return fig


def plot_outcomes(
    counts: Mapping[str, Mapping[str, int]], outcomes: Sequence[str], path: str | Path, *, title: str = ""
) -> Path:
    """``counts[label][outcome]``: stacked bars, one per controller."""
    plt = _plt()
    return _save(outcomes_figure(counts, outcomes, title=title), plt, Path(path))


def outcomes_figure(counts: Mapping[str, Mapping[str, int]], outcomes: Sequence[str], *, title: str = ""):
    """The figure of :func:`plot_outcomes` (the caller saves and closes it)."""
    plt = _plt()
    labels = list(counts)
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(labels) + 2) + 2.0, 4.5))
    bottom = np.zeros(len(labels))
    colours = {"tracked": "C2", "degraded": "C1", "diverged": "C3", "failsafe: too far": "C4"}
    for j, o in enumerate(outcomes):
        h = np.array([counts[lab].get(o, 0) for lab in labels], dtype=float)
        ax.bar(labels, h, bottom=bottom, label=o, color=colours.get(o, f"C{5 + j}"))
        bottom += h
    ax.set_ylabel("flights")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # beside the bars
    ax.tick_params(axis="x", labelrotation=30, labelsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig
