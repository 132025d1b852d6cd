"""The figures of ``plan --plot`` and of ``sweep`` read as they claim (issue 14, item 4).

The figures are built (not only written) and inspected: what each panel plots, against the
numbers it should plot; distinct colours; units on the axes; legends off the data; the point
labels the title promises; a colour scale that reads in cm.
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")

import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from conftest import ROOT, run_gameflight  # noqa: E402
from gameflight.config.mission import load_mission  # noqa: E402
from gameflight.planner import plan  # noqa: E402
from gameflight.report.flight_plots import alpha_beta_figure, pareto_figure  # noqa: E402
from gameflight.report.plan_plots import schedule_figure  # noqa: E402


@pytest.fixture(scope="module")
def schedule():
    return plan(load_mission(ROOT / "missions" / "viviani_drag.yaml"))


def test_gain_panels_one_block_each_with_distinct_colours_units_and_the_gains_they_claim(schedule):
    fig = schedule_figure(schedule)
    try:
        fig.canvas.draw()
        gain_axes = [ax for ax in fig.axes if ax.get_ylabel().startswith("||K|| to")]
        assert len(gain_axes) == 6  # thrust and body rates x position, velocity, attitude
        units = {ax.get_ylabel().split(" (", 1)[1][:-1] for ax in gain_axes}
        assert units == {"1/s^2", "1/s", "m/s^2", "rad/(m s)", "rad/m", "rad/s"}
        total = 0
        for ax in fig.axes:
            lines = ax.get_lines()
            colours = [mcolors.to_hex(line.get_color()) for line in lines]
            assert len(lines) <= 3 and len(set(colours)) == len(colours), ax.get_ylabel()
            total += len(lines) if ax in gain_axes else 0
            legend = ax.get_legend()
            if legend is not None:  # beside the panel, never over its data
                assert legend.get_window_extent().x0 >= ax.get_window_extent().x1 - 1.0
        assert total == 12
        # the panel "from position error" of the thrust row is ||K[:, tau, p]||, sample by sample
        (pos_tau,) = [ax for ax in gain_axes if ax.get_title().startswith("from position")]
        np.testing.assert_allclose(pos_tau.get_lines()[0].get_ydata(), np.linalg.norm(schedule.K[:, 0, 0:3], axis=1))
        (att_w,) = [ax for ax in gain_axes if ax.get_ylabel().endswith("(rad/s)")]
        for i, line in enumerate(att_w.get_lines()):
            np.testing.assert_allclose(line.get_ydata(), np.linalg.norm(schedule.K[:, 1 + i, 6:10], axis=1))
    finally:
        plt.close(fig)


def test_plan_plot_through_the_cli(tmp_path):
    png = tmp_path / "gains.png"
    res = run_gameflight("plan", "viviani_drag", "-o", tmp_path / "d.npz", "--plot", png, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _rows(alphas, betas, refused=()):
    """Sweep rows with effort and ISE of a made-up front, max error 1 cm x alpha^0.25 (a known map)."""
    out = []
    for a in alphas:
        for b in betas:
            status = "no saddle point" if (a, b) in refused else "ok"
            out.append(
                {
                    "alpha": a,
                    "beta": b,
                    "seed": 0,
                    "status": status,
                    "effort": 1.0 / a * (1.0 + (0.0 if math.isinf(b) else 1.0 / b)),
                    "ise_m2s": 3.0 + a,
                    "max_error_m": 0.01 * a**0.25 if status == "ok" else math.nan,
                }
            )
    return out


def test_pareto_labels_alpha_on_every_curve_when_it_says_so():
    alphas = (0.001, 0.01, 0.1, 1.0)
    fig = pareto_figure(_rows(alphas, (1.0, math.inf)))
    try:
        ax = fig.axes[0]
        labels = [t.get_text() for t in ax.texts]
        assert sorted(labels) == sorted([f"{a:.3g}" for a in alphas] * 2)
        assert ax.get_title() == "Pareto front over alpha (point labels: alpha)"
    finally:
        plt.close(fig)


def test_pareto_with_many_betas_labels_one_curve_and_says_which():
    alphas = (0.001, 0.01, 0.1, 1.0)
    betas = (0.01, 0.1, 1.0, 10.0, 100.0, math.inf)
    fig = pareto_figure(_rows(alphas, betas))
    try:
        ax = fig.axes[0]
        assert sorted(t.get_text() for t in ax.texts) == sorted(f"{a:.3g}" for a in alphas)
        assert "on the beta = inf curve" in ax.get_title()
        colours = [mcolors.to_hex(line.get_color()) for line in ax.get_lines()]
        assert len(set(colours)) == len(betas)  # one colour a curve, none repeated
        fig.canvas.draw()
        assert ax.get_legend().get_window_extent().x0 >= ax.get_window_extent().x1 - 1.0
    finally:
        plt.close(fig)


def test_alpha_beta_map_reads_in_cm_with_readable_cells():
    alphas = (0.001, 0.01, 0.1, 1.0)
    betas = (0.01, 1.0, math.inf)
    fig = alpha_beta_figure(_rows(alphas, betas, refused={(1.0, 0.01)}))
    try:
        ax, bar_ax = fig.axes
        (im,) = ax.get_images()
        assert isinstance(im.norm, mcolors.LogNorm)  # the scale is of cm, logarithmic: not log10 of cm
        cells = {(round(t.get_position()[0]), round(t.get_position()[1])): t for t in ax.texts}
        for i, a in enumerate(alphas):
            for j, b in enumerate(betas):
                t = cells[(j, i)]
                assert t.get_fontsize() >= 8
                if (a, b) == (1.0, 0.01):
                    assert t.get_text() == "no SP"
                else:
                    assert t.get_text() == f"{100 * 0.01 * a**0.25:.2g}"  # cm
        # ink: white on the darkest cell (the smallest error), black on the brightest (the largest)
        assert cells[(0, 0)].get_color() == "w" and cells[(1, 3)].get_color() == "k"
        fig.canvas.draw()
        ticks = [t.get_text() for t in bar_ax.get_yticklabels(minor=True) + bar_ax.get_yticklabels()]
        assert any(ticks) and all("times" not in t and "^" not in t for t in ticks), ticks
        assert "cm" in bar_ax.get_ylabel()
    finally:
        plt.close(fig)
