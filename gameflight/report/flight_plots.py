"""Figures of SITL flights and sweeps (matplotlib, Agg). Drawing only: every number comes computed.

- :func:`plot_flight`: the 3D path against the reference, and the position and
  yaw errors over time (``gameflight sitl --plot``);
- :func:`plot_sweep`: the Pareto front of the paper's Fig. 5 (ISE against
  control effort over alpha, one curve per beta) and, for a grid of alpha and
  beta, the maps of the alpha/beta study under disturbance (Figs. 6-7);
- :func:`plot_error_comparison`: position-error histories of several flights
  on one axis (the docs' version of Figs. 6-7).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gameflight.report import format_beta, pyplot
from gameflight.report.flight_report import axes_3d_readable

__all__ = ["plot_flight", "plot_sweep", "pareto_figure", "alpha_beta_figure", "plot_error_comparison"]


def _plt():
    return pyplot()


def plot_flight(
    result, path: str | Path, *, window: tuple[float, float] | None = None, title: str | None = None
) -> Path:
    """3D path vs reference, and ||p - p*|| (log scale) and yaw error over time, to a PNG."""
    plt = _plt()
    path = Path(path)
    fig = plt.figure(figsize=(12, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot(*result.p_ref.T, "k--", lw=1.0, label="reference")
    ax.plot(*result.p.T, "C0", lw=1.2, label="flown")
    ax.scatter(*result.p[0], color="C3", s=20, label="start")
    axes_3d_readable(ax)
    ax.legend(loc="upper left", fontsize=8)
    ax2 = fig.add_subplot(2, 2, 2)
    err = np.maximum(result.position_error, 1e-7)
    ax2.semilogy(result.t, err, "C0")
    ax2.set_ylabel("||p - p*|| (m)")
    ax2.grid(True, which="both", alpha=0.3)
    ax3 = fig.add_subplot(2, 2, 4, sharex=ax2)
    yaw_err = np.degrees((result.yaw - result.yaw_ref + np.pi) % (2 * np.pi) - np.pi)
    ax3.plot(result.t, yaw_err, "C1")
    ax3.set_ylabel("yaw error (deg)")
    ax3.set_xlabel("t (s)")
    ax3.grid(True, alpha=0.3)
    if window is not None:
        for a in (ax2, ax3):
            a.axvspan(window[0], window[1], color="0.9", zorder=0)
    meta = result.meta
    fig.suptitle(
        title
        or (
            f"{meta.get('mission')}: {meta.get('controller')}, "
            f"alpha = {meta.get('alpha')}, beta = {meta.get('beta')}; {meta.get('disturbance')}"
        ),
        fontsize=9,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_sweep(rows: Sequence[dict], outdir: str | Path) -> list[Path]:
    """Sweep figures into ``outdir``: ``pareto.png`` always, ``alpha_beta.png`` for a 2-D grid.

    See :func:`pareto_figure` and :func:`alpha_beta_figure` (the figures themselves).
    """
    plt = _plt()
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    for name, build in (("pareto.png", pareto_figure), ("alpha_beta.png", alpha_beta_figure)):
        fig = build(rows)
        if fig is None:
            continue
        f = outdir / name
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f)
    return files


def _beta3(beta) -> str:
    """beta to 3 significant digits for a figure ('inf' when infinite)."""
    return format_beta(math.inf) if beta == "inf" or math.isinf(float(beta)) else f"{float(beta):.3g}"


#: with more beta curves than this, alpha is labelled on one curve only (the labels would overlap)
PARETO_LABELLED_CURVES = 3


def pareto_figure(rows: Sequence[dict]):
    """ISE against control effort over alpha, one curve per beta (the paper's Fig. 5); None without a flown row.

    Each point is labelled with its alpha: on every curve for up to :data:`PARETO_LABELLED_CURVES`
    betas, else on the curve of the largest beta only (the title says which).
    """
    plt = _plt()
    ok = [r for r in rows if r["status"] == "ok"]
    if not ok:
        return None
    betas = sorted({r["beta"] for r in ok})
    labelled = betas if len(betas) <= PARETO_LABELLED_CURVES else [betas[-1]]
    fig, ax = plt.subplots(figsize=(7, 5.2))
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.9, len(betas))) if len(betas) > 10 else None
    for i, b in enumerate(betas):
        pts = {}
        for r in ok:
            if r["beta"] == b:
                pts.setdefault(r["alpha"], []).append((r["effort"], r["ise_m2s"]))
        a_sorted = sorted(pts)
        eff = [np.mean([p[0] for p in pts[a]]) for a in a_sorted]
        ise = [np.mean([p[1] for p in pts[a]]) for a in a_sorted]
        colour = colours[i] if colours is not None else f"C{i}"
        ax.plot(eff, ise, "o-", color=colour, label=f"beta = {_beta3(b)}")
        if b in labelled:
            for a, e, s in zip(a_sorted, eff, ise):
                ax.annotate(f"{a:.3g}", (e, s), fontsize=8, xytext=(3, 3), textcoords="offset points", color=colour)
    ax.set_xscale("log")
    ax.set_xlabel("control effort  int u^T u dt  ((m/s^2)^2 s + (rad/s)^2 s)")
    ax.set_ylabel("ISE  int ||p - p*||^2 dt  (m^2 s)")
    if len(labelled) == len(betas):
        which = "point labels: alpha"
    else:
        which = f"point labels: alpha, on the beta = {_beta3(labelled[0])} curve"
    ax.set_title(f"Pareto front over alpha ({which})", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    return fig


def alpha_beta_figure(rows: Sequence[dict]):
    """The alpha x beta map of the max position error in the window (cm), or None for a 1-D sweep.

    Colour on a logarithmic scale whose colour bar reads in cm (not log10 of cm); each cell says its
    value (or why it was not flown: no SP = no saddle point, fast = gains too fast for the loop rate),
    in black or white, whichever reads on that cell's colour.
    """
    import matplotlib.colors as mcolors
    import matplotlib.ticker as mticker

    plt = _plt()
    ok = [r for r in rows if r["status"] == "ok"]
    alphas = sorted({r["alpha"] for r in rows})
    all_betas = sorted({r["beta"] for r in rows})
    if not ok or len(alphas) < 2 or len(all_betas) < 2:
        return None
    grid = {(r["alpha"], r["beta"]): [] for r in rows}
    for r in ok:
        grid[(r["alpha"], r["beta"])].append(r["max_error_m"])
    m = np.full((len(alphas), len(all_betas)), np.nan)
    for (a, b), v in grid.items():
        if v:
            m[alphas.index(a), all_betas.index(b)] = np.mean(v) * 100.0  # cm
    finite = m[np.isfinite(m) & (m > 0)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (1e-3, 1.0)
    if hi <= lo:
        lo, hi = lo / 2.0, hi * 2.0
    norm = mcolors.LogNorm(vmin=lo, vmax=hi)
    cmap = plt.get_cmap("viridis").with_extremes(bad="white")
    fig, ax = plt.subplots(figsize=(max(7.0, 1.1 * len(all_betas) + 2.5), max(5.0, 0.7 * len(alphas) + 1.8)))
    im = ax.imshow(np.ma.masked_invalid(m), origin="lower", aspect="auto", cmap=cmap, norm=norm)
    ax.set_xticks(range(len(all_betas)), [_beta3(b) for b in all_betas], rotation=45, fontsize=9)
    ax.set_yticks(range(len(alphas)), [f"{a:.3g}" for a in alphas], fontsize=9)
    ax.set_xlabel("beta (disturbance penalty)")
    ax.set_ylabel("alpha (control penalty)")
    why = {(r["alpha"], r["beta"]): r["status"] for r in rows if r["status"] != "ok"}
    short = {"no saddle point": "no SP", "unstable at rate": "fast", "diverged": "div"}
    for i in range(len(alphas)):
        for j in range(len(all_betas)):
            if np.isnan(m[i, j]):  # refused or failed: say why, in black on the blank cell
                status = why.get((alphas[i], all_betas[j]), "")
                ax.text(j, i, short.get(status, status), ha="center", va="center", fontsize=9, color="k")
            else:
                r_, g_, b_, _ = cmap(norm(max(m[i, j], lo)))
                ink = "k" if 0.299 * r_ + 0.587 * g_ + 0.114 * b_ > 0.5 else "w"
                ax.text(j, i, f"{m[i, j]:.2g}", ha="center", va="center", fontsize=9, color=ink)
    bar = fig.colorbar(im, ax=ax)
    bar.set_label("max position error in the window (cm, log scale)")
    plain = mticker.FuncFormatter(lambda v, _pos: f"{v:.3g}")  # 4, 6, 10 cm: not 4 x 10^0
    bar.ax.yaxis.set_major_formatter(plain)
    bar.ax.yaxis.set_minor_formatter(plain)
    bar.ax.tick_params(which="both", labelsize=8)
    ax.set_title(
        "max position error after convergence, cm\n(no SP: no saddle point; fast: gains too fast for the loop rate)",
        fontsize=9,
    )
    fig.tight_layout()
    return fig


def plot_error_comparison(results: Sequence, labels: Sequence[str], path: str | Path, *, title: str = "") -> Path:
    """Position-error norm (log scale) and per-axis error of several flights over time."""
    plt = _plt()
    path = Path(path)
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i, (r, lab) in enumerate(zip(results, labels)):
        axes[0].semilogy(r.t, np.maximum(r.position_error, 1e-7), color=f"C{i}", label=lab)
        e = r.p - r.p_ref
        axes[1].plot(r.t, e[:, 0], color=f"C{i}", lw=1.0)
        axes[1].plot(r.t, e[:, 2], color=f"C{i}", lw=1.0, ls="--")
    axes[0].set_ylabel("||p - p*|| (m)")
    axes[0].grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].set_ylabel("x error (solid), z error (dashed) (m)")
    axes[1].set_ylim(-0.3, 0.3)
    axes[1].set_xlabel("t (s)")
    axes[1].grid(True, alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
