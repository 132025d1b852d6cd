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

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gameflight.report import format_beta

__all__ = ["plot_flight", "plot_sweep", "plot_error_comparison"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_zlabel("z up (m)")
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
    """Sweep figures into ``outdir``: ``pareto.png`` always, ``alpha_beta.png`` for a 2-D grid."""
    plt = _plt()
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    ok = [r for r in rows if r["status"] == "ok"]
    files: list[Path] = []
    if not ok:
        return files
    betas = sorted({r["beta"] for r in ok})
    alphas = sorted({r["alpha"] for r in rows})
    fig, ax = plt.subplots(figsize=(6.5, 5))
    for i, b in enumerate(betas):
        pts = {}
        for r in ok:
            if r["beta"] == b:
                pts.setdefault(r["alpha"], []).append((r["effort"], r["ise_m2s"]))
        a_sorted = sorted(pts)
        eff = [np.mean([p[0] for p in pts[a]]) for a in a_sorted]
        ise = [np.mean([p[1] for p in pts[a]]) for a in a_sorted]
        ax.plot(eff, ise, "o-", color=f"C{i % 10}", label=f"beta = {format_beta(b)}")
        if len(betas) <= 3:
            for a, e, s in zip(a_sorted, eff, ise):
                ax.annotate(f"{a:g}", (e, s), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlabel("control effort  int u^T u dt")
    ax.set_ylabel("ISE  int ||p - p*||^2 dt  (m^2 s)")
    ax.set_title("Pareto front over alpha (labels: alpha)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    f = outdir / "pareto.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    files.append(f)

    all_betas = sorted({r["beta"] for r in rows})
    if len(alphas) > 1 and len(all_betas) > 1:
        grid = {(r["alpha"], r["beta"]): [] for r in rows}
        for r in ok:
            grid[(r["alpha"], r["beta"])].append(r["max_error_m"])
        m = np.full((len(alphas), len(all_betas)), np.nan)
        for (a, b), v in grid.items():
            if v:
                m[alphas.index(a), all_betas.index(b)] = np.mean(v)
        fig, ax = plt.subplots(figsize=(7, 5))
        im = ax.imshow(np.log10(m * 100), origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(all_betas)), [format_beta(b) for b in all_betas], rotation=45, fontsize=7)
        ax.set_yticks(range(len(alphas)), [f"{a:g}" for a in alphas], fontsize=7)
        ax.set_xlabel("beta")
        ax.set_ylabel("alpha")
        why = {(r["alpha"], r["beta"]): r["status"] for r in rows if r["status"] != "ok"}
        short = {"no saddle point": "no SP", "unstable at rate": "fast", "diverged": "div"}
        for i in range(len(alphas)):
            for j in range(len(all_betas)):
                if np.isnan(m[i, j]):  # refused or failed: say why, in black on the blank cell
                    status = why.get((alphas[i], all_betas[j]), "")
                    ax.text(j, i, short.get(status, status), ha="center", va="center", fontsize=6, color="k")
                else:
                    ax.text(j, i, f"{m[i, j] * 100:.2g}", ha="center", va="center", fontsize=6, color="w")
        fig.colorbar(im, ax=ax, label="log10 max position error in window (cm)")
        ax.set_title(
            "max position error after convergence, cm (no SP: no saddle point; fast: gains too fast for the loop rate)",
            fontsize=8,
        )
        fig.tight_layout()
        f = outdir / "alpha_beta.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f)
    return files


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
