"""Figures and the HTML page of ``gameflight report`` (also ``sitl --plot`` and ``fly --plot``). Drawing only.

Each figure takes a flight record (:class:`gameflight.logs.record.FlightRecord`: series with their own times,
phases, the scored window, mode / armed / failsafe intervals), draws what the log holds and says "not in this
log" where it holds nothing:

- ``path``: the 3-D path against the reference (ENU);
- ``errors``: ||p - p*|| (log scale) and the yaw error over time, the phases shaded and the scored window
  labelled;
- ``rates``: commanded against measured body rates, one panel per axis (FLU);
- ``thrust``: thrust sent against the hover estimate (and the true hover throttle of a sitl log), and the
  vertical acceleration;
- ``timing``: saturation flags, the loop period and the pose age;
- ``timeline``: the autopilot's modes, armed, failsafes, and the phases.

:func:`write_figures` saves them as PNG; :func:`html_page` builds one self-contained page (figures as base64
PNG ``data:`` URIs, the metrics table, no external resource: a Content-Security-Policy forbids any).
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from gameflight.report import pyplot

__all__ = ["FIGURES", "draw_figure", "write_figures", "plot_overview", "html_page", "figure_png", "flight_summary_rows"]

FIGURES = ("path", "errors", "rates", "thrust", "timing", "timeline")
_PHASE_COLOURS = {
    "entry": "#f3e1c7",
    "prestream": "#eeeeee",
    "take-off": "#f3e1c7",
    "join": "#f3e1c7",
    "tracking": "#dbe9f6",
    "hold": "#e0f0dc",
    "end": "#e0f0dc",
}


def _plt():
    return pyplot()


def _missing(ax, what: str) -> None:
    # a 3-D axes (the path) places 2-D text with text2D: its text() wants x, y, z (a ULog without position
    # raised TypeError there, issue 22 item 9)
    text = getattr(ax, "text2D", ax.text)
    text(0.5, 0.5, f"{what}: not in this log", ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])


def _shade(ax, record, *, label: bool = False) -> None:
    for iv in record.phases:
        ax.axvspan(iv.t0_s, iv.t1_s, color=_PHASE_COLOURS.get(iv.label, "0.95"), zorder=0, lw=0)
        if label:
            ax.text(
                0.5 * (iv.t0_s + iv.t1_s), 1.01, iv.label, transform=ax.get_xaxis_transform(), ha="center",
                va="bottom", fontsize=7, color="0.3",
            )  # fmt: skip
    if record.window_s is not None:
        a, b = record.window_s
        ax.axvline(a, color="k", ls=":", lw=0.9)
        ax.axvline(b, color="k", ls=":", lw=0.9)


def _window_label(ax, record) -> None:
    if record.window_s is None:
        return
    a, b = record.window_s
    ax.annotate(
        "", xy=(b, 0.85), xytext=(a, 0.85), xycoords=ax.get_xaxis_transform(),
        arrowprops={"arrowstyle": "<->", "color": "k", "lw": 0.9},
    )  # fmt: skip
    ax.text(
        0.5 * (a + b), 0.87, f"scored window {a:.4g}-{b:.4g} s", transform=ax.get_xaxis_transform(), ha="center",
        va="bottom", fontsize=8, bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.6", "lw": 0.5},
    )  # fmt: skip


def draw_path(fig, record, spec=111) -> None:
    ax = fig.add_subplot(spec, projection="3d")
    if record.position is None:
        _missing(ax, "position")
        return
    p = record.position.values
    if record.position_ref is not None:
        r = record.position_ref.values
        ok = np.isfinite(r).all(axis=1)
        ax.plot(*r[ok].T, "k--", lw=1.0, label="reference")
    ax.plot(*p.T, "C0", lw=1.2, label="flown")
    ax.scatter(*p[0], color="C3", s=20, label="start")
    axes_3d_readable(ax)
    ax.legend(loc="upper left", fontsize=8)


def axes_3d_readable(ax) -> None:
    """Labels and at most four ticks per axis of a 3-D path (matplotlib's default crowds a small axis's tick
    labels into each other)."""
    from matplotlib.ticker import MaxNLocator

    ax.set_xlabel("x east (m)", labelpad=6)
    ax.set_ylabel("y north (m)", labelpad=6)
    ax.set_zlabel("z up (m)", labelpad=6)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(nbins=4))
    ax.tick_params(labelsize=7)


#: readable names of the saturation channels the logs carry (gameflight's CSV: "any"; the engine's per channel)
SATURATION_LABELS = {
    "any": "any limit",
    "tau_low": "thrust low",
    "tau_high": "thrust high",
    "rate_x": "rate x",
    "rate_y": "rate y",
    "rate_z": "rate z",
}


def draw_errors(ax_pos, ax_yaw, record) -> None:
    err = record.position_error()
    if err is None:
        _missing(ax_pos, "position reference")
    else:
        _shade(ax_pos, record, label=True)
        ok = np.isfinite(err.values)
        ax_pos.semilogy(err.t_s[ok], np.maximum(err.values[ok], 1e-7), "C0", lw=1.0)
        ax_pos.set_ylabel("||p - p*|| (m)")
        ax_pos.grid(True, which="both", alpha=0.3)
        _window_label(ax_pos, record)
    yerr = record.yaw_error()
    if yerr is None:
        _missing(ax_yaw, "yaw reference")
    else:
        _shade(ax_yaw, record)
        ax_yaw.plot(yerr.t_s, np.degrees(yerr.values), "C1", lw=1.0)
        ax_yaw.set_ylabel("yaw error (deg)")
        ax_yaw.grid(True, alpha=0.3)
    ax_yaw.set_xlabel("t (s)")


def _draw_rates(fig, record) -> None:
    axes = fig.subplots(3, 1, sharex=True)
    if record.rates_cmd is None and record.rates_meas is None:
        for ax in axes:
            _missing(ax, "body rates")
        return
    for i, ax in enumerate(axes):
        _shade(ax, record, label=(i == 0))
        # measured below, commanded on top in a contrasting dashed step: where the rate loop follows its command
        # the two coincide, and the command must still be seen (drawn under, it was hidden)
        if record.rates_meas is not None:
            ax.plot(record.rates_meas.t_s, record.rates_meas.values[:, i], "C0", lw=1.6, alpha=0.75,
                    label="measured", zorder=2)  # fmt: skip
        if record.rates_cmd is not None:
            ax.step(record.rates_cmd.t_s, record.rates_cmd.values[:, i], where="post", color="C3", lw=0.9,
                    ls=(0, (4, 2)), label="commanded", zorder=3)  # fmt: skip
        ax.set_ylabel(f"omega {'xyz'[i]} (rad/s)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    if record.rates_meas is None:
        axes[0].set_title("measured body rates: not in this log", fontsize=8)
    axes[-1].set_xlabel("t (s), body FLU")


def _draw_thrust(fig, record) -> None:
    ax, ax2 = fig.subplots(2, 1, sharex=True)
    if record.thrust_sent is None and record.hover_estimate is None:
        _missing(ax, "thrust sent")
    else:
        _shade(ax, record, label=True)
        if record.thrust_sent is not None:
            ax.plot(record.thrust_sent.t_s, record.thrust_sent.values, "C0", lw=0.9, label="thrust sent")
        if record.hover_estimate is not None:
            ax.plot(record.hover_estimate.t_s, record.hover_estimate.values, "C3", lw=1.3, label="hover estimate")
        if record.hover_true is not None:
            ax.plot(record.hover_true.t_s, record.hover_true.values, "k--", lw=1.0, label="true hover (sitl)")
        ax.set_ylabel("normalised thrust")
        ax.legend(fontsize=8, loc="upper right")
        ax.grid(alpha=0.3)
    if record.a_up is None:
        _missing(ax2, "vertical acceleration")
    else:
        _shade(ax2, record)
        ok = np.isfinite(record.a_up.values)
        ax2.plot(record.a_up.t_s[ok], record.a_up.values[ok], "C2", lw=0.8)
        ax2.set_ylabel("a_up (m/s^2)")
        ax2.grid(alpha=0.3)
    ax2.set_xlabel("t (s)")


def _draw_timing(fig, record) -> None:
    ax_s, ax_p, ax_a = fig.subplots(3, 1, sharex=True)
    if record.saturation is None:
        _missing(ax_s, "saturation")
    else:
        _shade(ax_s, record, label=True)
        flags = np.asarray(record.saturation.values).reshape(len(record.saturation.t_s), -1)
        names = [
            SATURATION_LABELS.get(n, n) for n in
            (record.saturation_names[j] if j < len(record.saturation_names) else f"channel {j}"
             for j in range(flags.shape[1]))
        ]  # fmt: skip
        for j in range(flags.shape[1]):
            ax_s.step(record.saturation.t_s, 1.1 * j + flags[:, j], where="post", lw=1.0, label=names[j])
        ax_s.set_yticks([1.1 * j + 0.5 for j in range(flags.shape[1])], names, fontsize=7)
        ax_s.set_ylabel("clipped (1 = at the limit)")
    if record.loop_period is None:
        _missing(ax_p, "loop period")
    else:
        _shade(ax_p, record)
        ax_p.plot(record.loop_period.t_s, 1e3 * record.loop_period.values, "C0", lw=0.8)
        ax_p.set_ylabel("loop period (ms)")
        ax_p.grid(alpha=0.3)
    if record.pose_age is None:
        _missing(ax_a, "pose age")
    else:
        _shade(ax_a, record)
        ax_a.plot(record.pose_age.t_s, 1e3 * record.pose_age.values, "C1", lw=0.8)
        ax_a.set_ylabel("pose age (ms)")
        ax_a.grid(alpha=0.3)
    ax_a.set_xlabel("t (s)")


def _draw_timeline(fig, record) -> None:
    ax = fig.subplots(1, 1)
    rows = [("phase", record.phases), ("mode", record.modes), ("armed", record.armed), ("failsafe", record.failsafes)]
    for y, (name, ivs) in enumerate(rows):
        for j, iv in enumerate(ivs):
            width = max(iv.t1_s - iv.t0_s, 0.0)
            colour = _PHASE_COLOURS.get(iv.label, f"C{j % 10}") if name == "phase" else f"C{(j + y) % 10}"
            if name == "armed":
                colour = "C2"
            if name == "failsafe":
                colour = "C3"
            if width > 0:
                ax.broken_barh([(iv.t0_s, width)], (y - 0.4, 0.8), facecolors=colour, alpha=0.6)
            else:
                ax.plot([iv.t0_s], [y], "v", color=colour, ms=8)
            ax.text(iv.t0_s + 0.5 * width, y, iv.label, ha="center", va="center", fontsize=7, clip_on=True)
        if not ivs:
            ax.text(0.01, y, "none in this log", va="center", fontsize=7, color="0.4",
                    transform=ax.get_yaxis_transform())  # fmt: skip
    ax.set_yticks(range(len(rows)), [r[0] for r in rows])
    ax.set_ylim(-0.6, len(rows) - 0.4)
    t0, t1 = record.t_span_s
    spans = [iv.t1_s for _, ivs in rows for iv in ivs] + [t1]
    ax.set_xlim(min([t0] + [iv.t0_s for _, ivs in rows for iv in ivs]), max(spans) if spans else 1.0)
    ax.set_xlabel("t (s)")
    ax.grid(axis="x", alpha=0.3)


def draw_figure(name: str, record):
    """The figure ``name`` (one of :data:`FIGURES`) of a record, as a matplotlib Figure (the caller closes it)."""
    plt = _plt()
    if name == "path":
        fig = plt.figure(figsize=(7, 6))
        draw_path(fig, record)
    elif name == "errors":
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
        draw_errors(a1, a2, record)
    elif name == "rates":
        fig = plt.figure(figsize=(10, 7))
        _draw_rates(fig, record)
    elif name == "thrust":
        fig = plt.figure(figsize=(10, 6))
        _draw_thrust(fig, record)
    elif name == "timing":
        fig = plt.figure(figsize=(10, 6))
        _draw_timing(fig, record)
    elif name == "timeline":
        fig = plt.figure(figsize=(10, 3))
        _draw_timeline(fig, record)
    else:
        raise ValueError(f"unknown figure {name!r}; figures: {', '.join(FIGURES)}")
    fig.suptitle(f"{Path(str(record.path)).name} ({record.source}): {name}", fontsize=9)
    fig.tight_layout()
    return fig


def figure_png(fig, dpi: int = 90) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    _plt().close(fig)
    return buf.getvalue()


def write_figures(record, outdir: str | Path, *, dpi: int = 90) -> dict[str, Path]:
    """Every figure of :data:`FIGURES` as ``outdir/<name>.png``; returns name -> path."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    out = {}
    for name in FIGURES:
        path = outdir / f"{name}.png"
        path.write_bytes(figure_png(draw_figure(name, record), dpi))
        out[name] = path
    return out


def plot_overview(record, path: str | Path, *, title: str | None = None) -> Path:
    """The ``sitl --plot`` / ``fly --plot`` summary PNG: the 3-D path, and the errors with the phases and the
    scored window labelled (the report's ``path`` and ``errors`` figures side by side)."""
    plt = _plt()
    path = Path(path)
    fig = plt.figure(figsize=(12, 5))
    draw_path(fig, record, 121)
    a1 = fig.add_subplot(2, 2, 2)
    a2 = fig.add_subplot(2, 2, 4, sharex=a1)
    draw_errors(a1, a2, record)
    m = record.meta
    fig.suptitle(
        title
        or f"{m.get('mission')}: {m.get('controller')}, alpha = {m.get('alpha')}, beta = {m.get('beta')}; "
        f"{m.get('disturbance')}",
        fontsize=9,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _cell(v) -> str:
    if v is None:
        return "&ndash;"
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


_COLUMNS = (
    ("phase", "phase"),
    ("t0_s", "from (s)"),
    ("t1_s", "to (s)"),
    ("duration_s", "duration (s)"),
    ("rms_error_m", "RMS error (m)"),
    ("max_error_m", "max error (m)"),
    ("max_yaw_error_deg", "max yaw error (deg)"),
    ("ise_m2s", "ISE (m^2 s)"),
    ("saturation_s", "saturated (s)"),
    ("mean_thrust", "mean thrust"),
)


def _mapping(v) -> dict:
    return v if isinstance(v, dict) else {}


def _fmt_num(v, spec: str) -> str:
    """``v`` formatted with ``spec`` if it is a number, else as written (a summary.json is a file: any type)."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return format(v, spec)
    return str(v)


def flight_summary_rows(summary: dict) -> list[tuple[str, str]]:
    """(label, text) of a fly flight's ``summary.json``: how it ended, the handover, the loop's overruns, the hover
    estimate, the planned entry; [] without a summary. A field of an unexpected type is shown as written."""
    summary = _mapping(summary)
    if not summary:
        return []
    rows = []
    if summary.get("reason"):
        detail = f" ({summary['detail']})" if summary.get("detail") else ""
        rows.append(("end reason", f"{summary['reason']}{detail}"))
    if summary.get("handover_mode"):
        acked = "acknowledged" if summary.get("handover_acked") else "not acknowledged"
        rows.append(("handover", f"{summary['handover_mode']} ({acked})"))
    loop = _mapping(summary.get("loop"))
    if "overruns" in loop:
        rows.append(("overruns", f"{loop['overruns']} of {loop.get('ticks', '?')} ticks"))
    hov = _mapping(summary.get("hover_estimate"))
    if hov.get("enabled"):
        final_txt = _fmt_num(hov.get("final"), ".4f")
        rows.append(("hover estimate", f"{final_txt} ({hov.get('status')}; seed {hov.get('seed')})"))
    elif hov:
        rows.append(("hover estimate", "off"))
    entry = _mapping(summary.get("entry"))
    if entry.get("mode") == "plan" and entry.get("entry_s") is not None:
        entry_s, distance = _fmt_num(entry["entry_s"], ".2f"), _fmt_num(entry.get("distance_m", 0), ".2f")
        rows.append(("entry", f"{entry.get('kind')} of {entry_s} s from {distance} m"))
    elif entry:
        rows.append(("entry", str(entry.get("mode"))))
    if summary.get("flown_s") is not None:
        rows.append(("flown", f"{_fmt_num(summary['flown_s'], '.2f')} s"))
    return rows


def html_page(record, metrics: list, pngs: dict[str, bytes], *, extra: dict | None = None) -> str:
    """One self-contained HTML page: the metrics table per phase, the figures (base64 PNG), notes, metadata."""
    title = f"gameflight report: {Path(str(record.path)).name}"
    rows = "\n".join(
        "<tr>" + "".join(f"<td>{_cell(m.as_dict()[k])}</td>" for k, _ in _COLUMNS) + "</tr>" for m in metrics
    )
    head = "".join(f"<th>{html.escape(label)}</th>" for _, label in _COLUMNS)
    figs = "\n".join(
        f'<figure id="fig-{html.escape(name)}"><img alt="{html.escape(name)}" '
        f'src="data:image/png;base64,{base64.b64encode(png).decode("ascii")}"><figcaption>{html.escape(name)}'
        "</figcaption></figure>"
        for name, png in pngs.items()
    )
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in record.notes) or "<li>none</li>"
    info = {"source": record.source, "log": str(record.path)} | (extra or {})
    info_rows = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{_cell(v)}</td></tr>" for k, v in info.items())
    flight = flight_summary_rows(record.meta.get("summary") or {})
    flight_html = (
        '<h2>Flight</h2><table id="flight">'
        + "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in flight)
        + "</table>"
        if flight
        else ""
    )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="default-src 'none'; img-src data:; style-src 'unsafe-inline'">
<title>{html.escape(title)}</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; color: #222; }}
table {{ border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.9em; }}
th, td {{ border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: right; }}
th {{ background: #eef; }}
figure {{ margin: 1em 0; }} img {{ max-width: 100%; border: 1px solid #ddd; }}
</style></head>
<body>
<h1>{html.escape(title)}</h1>
<table id="info">{info_rows}</table>
{flight_html}
<h2>Metrics per phase</h2>
<table id="metrics"><thead><tr>{head}</tr></thead><tbody>
{rows}
</tbody></table>
<h2>What the log lacks</h2><ul id="notes">{notes}</ul>
<h2>Figures</h2>
{figs}
</body></html>
"""
