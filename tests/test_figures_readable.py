"""Issue 21, figures: what a user saw wrong in the report, campaign and identify figures, checked on the laid-out
matplotlib figures (the renderer's extents of the artists), not by eye.

- campaign ``outcomes.png``: the legend over the bars; ``error_vs_parameters.png``: tick labels overlapping;
- the 3-D path: tick labels overlapping;
- the rates panel: the commanded line hidden under the measured one;
- the saturation panel: a y label "any";
- identify: the note cut at the figure's right edge.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from gameflight.logs.record import FlightRecord, Series  # noqa: E402
from gameflight.report.campaign_plots import error_vs_parameters_figure, outcomes_figure  # noqa: E402
from gameflight.report.flight_report import draw_figure, draw_path  # noqa: E402
from gameflight.report.identify_plots import identification_figure  # noqa: E402


def _extents(fig, artists):
    renderer = fig.canvas.get_renderer()
    return [a.get_window_extent(renderer) for a in artists if a.get_visible() and a.get_text()]


def _overlapping(boxes) -> list:
    return [(a, b) for i, a in enumerate(boxes) for b in boxes[i + 1 :] if a.overlaps(b)]


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def test_the_outcomes_legend_covers_no_bar():
    """200 flights for every controller: the bars fill the axes, so a legend inside them covered bars."""
    counts = {name: {"tracked": 150, "degraded": 30, "diverged": 20} for name in ("game", "geometric", "cascade")}
    fig = outcomes_figure(counts, ["tracked", "degraded", "diverged", "failsafe: too far"])
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    (ax,) = fig.axes
    legend = ax.get_legend().get_window_extent(renderer)
    bars = [p.get_window_extent(renderer) for p in ax.patches if p.get_height() > 0]
    assert bars and not any(legend.overlaps(b) for b in bars)
    assert legend.x1 <= fig.bbox.x1 + 1  # and it is inside the figure


def test_error_vs_parameters_tick_labels_and_legend_do_not_collide():
    rng = np.random.default_rng(0)
    # the shipped campaign's quantities (viviani_uncertain), with their ranges: small decimals side by side collided
    centres = {"hover_sag_per_s": np.linspace(0.0, 0.0036, 8), "pose_noise_m": np.linspace(0.0002, 0.0018, 8),
               "latency_s": np.linspace(0.0, 0.02, 5), "attitude_noise_rad": np.linspace(0.0005, 0.0045, 8),
               "wind_direction_deg": np.linspace(20.0, 340.0, 8)}  # fmt: skip
    keys = list(centres)
    series = {
        k: {c: (centres[k], 10 ** rng.uniform(-1.7, -0.4, len(centres[k]))) for c in ("game", "cascade")} for k in keys
    }  # fmt: skip  (less than a decade in y: matplotlib labels the minor ticks too)
    fig = error_vs_parameters_figure(series, {k: "" for k in keys}, tracked_m=0.05, title="shipped campaign")
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert len(panels) == len(keys)
    for ax in panels:
        labels = _extents(fig, ax.get_xticklabels())
        assert len(labels) >= 2 and not _overlapping(labels), ax.get_xlabel()
        y_labels = _extents(fig, ax.get_yticklabels() + ax.get_yticklabels(minor=True))
        assert y_labels and not _overlapping(y_labels), ax.get_xlabel()
    legend = fig.legends[0].get_window_extent(renderer)
    for ax in panels:  # the legend in its own band: over no panel, its tick labels or its axis label
        assert not legend.overlaps(ax.get_tightbbox(renderer)), ax.get_xlabel()


def _record(n: int = 800) -> FlightRecord:
    t = np.arange(n) * 0.005
    w = 2 * np.pi * t / t[-1]  # the Viviani curve's extent: x 0..2, y -1..1, z 0..2.5 m (from the ground)
    p = np.stack([1.0 + np.cos(w), np.sin(2 * w), 1.25 + 1.25 * np.sin(w)], axis=1)
    rates = np.stack([0.3 * np.sin(3 * t), 0.2 * np.cos(2 * t), 0.05 * t / t[-1]], axis=1)
    sat = (np.abs(np.sin(t)) > 0.95).astype(float)[:, None]
    return FlightRecord(
        source="fly", path=Path("flight.csv"), position=Series(t, p), position_ref=Series(t, p + 0.01),
        rates_cmd=Series(t, rates), rates_meas=Series(t, rates), saturation=Series(t, sat), saturation_names=("any",),
    )  # fmt: skip


@pytest.mark.parametrize("layout", ["report", "overview"])
def test_the_3d_path_tick_labels_do_not_collide(layout):
    """The report's path figure, and the path in half of the 12 x 5 inch ``--plot`` overview."""
    if layout == "report":
        fig = draw_figure("path", _record())
    else:
        fig = plt.figure(figsize=(12, 5))
        draw_path(fig, _record(), 121)
        fig.tight_layout()
    fig.canvas.draw()
    ax = fig.axes[0]
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        labels = _extents(fig, axis.get_ticklabels())
        assert len(labels) >= 2 and not _overlapping(labels), axis.get_label_text()


def test_the_commanded_rates_are_drawn_over_the_measured_ones():
    """A rate loop that follows its command exactly: the measured line lies on the commanded one; the commanded
    line is drawn above it, in another colour and dashed, so that it is seen."""
    fig = draw_figure("rates", _record())
    for ax in fig.axes:
        by_label = {line.get_label(): line for line in ax.get_lines()}
        cmd, meas = by_label["commanded"], by_label["measured"]
        assert cmd.get_zorder() > meas.get_zorder()
        assert cmd.get_color() != meas.get_color() and cmd.get_linestyle() != "-"


def test_the_saturation_panel_says_what_its_flag_means():
    fig = draw_figure("timing", _record())
    ax = fig.axes[0]
    ticks = [t.get_text() for t in ax.get_yticklabels()]
    assert ticks == ["any limit"] and ax.get_ylabel() != "any" and "limit" in ax.get_ylabel()


def test_the_identify_note_stays_inside_the_figure():
    """A long note (what identify could not determine, with its reason): wrapped, every word inside the figure."""
    note = (
        "rate loop not determined: the commanded body rates never stepped by more than 0.2 rad/s in a window of "
        "3 s with the vehicle in the air (kept from the base vehicle file: none)"
    )
    outcome = SimpleNamespace(
        hover=None, curve=None, curve_signal="thrust", rates=(None, None, None), notes=[note],
        record=SimpleNamespace(path=Path("flights/viviani-20261222T093500Z-ab12/flight.csv"), source="fly"),
    )  # fmt: skip
    fig = identification_figure(outcome)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    texts = [t for ax in fig.axes for t in ax.texts if "rate loop not determined" in t.get_text()]
    assert len(texts) == 1
    box = texts[0].get_window_extent(renderer)
    assert box.x1 <= fig.bbox.x1 and box.x0 >= fig.bbox.x0
    assert "(kept from the base vehicle file: none)" in " ".join(texts[0].get_text().split())  # nothing cut
