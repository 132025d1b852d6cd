"""The figure of ``gameflight identify``: the fits against the data they came from. Drawing only."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from gameflight.report import pyplot

__all__ = ["plot_identification", "identification_figure"]


def plot_identification(outcome, path: str | Path, *, span_s: float = 3.0) -> Path:
    """Hover-throttle line, thrust curve, and per axis the measured, fitted and commanded rates over the
    ``span_s`` seconds where the command moves most (the fit's samples). ``outcome``: an IdentifyOutcome."""
    path = Path(path)
    fig = identification_figure(outcome, span_s=span_s)
    plt = pyplot()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


#: characters per line of the identify note at its 7 pt monospace in its third of a 12-inch figure
NOTE_WIDTH = 58


def identification_figure(outcome, *, span_s: float = 3.0):
    """The figure of :func:`plot_identification` (laid out; the caller saves and closes it)."""
    plt = pyplot()

    fig = plt.figure(figsize=(12, 8))
    ax = fig.add_subplot(2, 3, 1)
    hv = outcome.hover
    if hv is not None:
        ax.plot(hv.thrust_up, hv.accel_plus_g, ".", ms=2, alpha=0.4, color="C0", label="samples")
        x = np.linspace(float(hv.thrust_up.min()), float(hv.thrust_up.max()), 50)
        h = hv.hover_throttle
        ax.plot(x, hv.slope_m_s2.value * x, "k-", label=f"h = {h.value:.4f} [{h.low:.4f}, {h.high:.4f}]")
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "not identified", ha="center", transform=ax.transAxes)
    ax.set_xlabel("thrust sent, upward part  T R33")
    ax.set_ylabel("a_up + g (m/s^2)")
    ax.set_title("hover throttle: a_up + g = (g / h) T_up", fontsize=9)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(2, 3, 2)
    cv = outcome.curve
    if cv is not None:
        ax.plot(cv.signal, cv.specific_thrust, ".", ms=2, alpha=0.4, color="C1", label="samples")
        s = np.linspace(0.0, max(float(cv.signal.max()), 0.05), 80)
        c1, c2 = cv.fit.theta
        k = cv.thr_mdl_fac
        ax.plot(s, c1 * s * s + c2 * s, "k-", label=f"k = {k.value:.3f} [{k.low:.3f}, {k.high:.3f}]")
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "not identified", ha="center", transform=ax.transAxes)
    ax.set_xlabel(f"signal s ({outcome.curve_signal})")
    ax.set_ylabel("(a_up + g) / R33 (m/s^2)")
    ax.set_title("thrust curve: c1 s^2 + c2 s, k = THR_MDL_FAC", fontsize=9)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(2, 3, 3)
    ax.axis("off")
    lines = [f"log: {Path(str(outcome.record.path)).name} ({outcome.record.source})"]
    for name, f in zip(("x", "y", "z"), outcome.rates):
        if f is None:
            lines.append(f"rate {name}: not identified")
            continue
        lines.append(
            f"rate {name}: T = {f.time_constant_s.value * 1e3:.1f} ms "
            f"[{f.time_constant_s.low * 1e3:.1f}, {f.time_constant_s.high * 1e3:.1f}]"
        )
        lines.append(
            f"    delay {f.delay_s.value * 1e3:.1f} ms [{f.delay_s.low * 1e3:.1f}, {f.delay_s.high * 1e3:.1f}], "
            f"gain {f.gain.value:.3f}, rms {f.rms_rad_s:.3g} rad/s"
        )
    for note in outcome.notes[:6]:  # wrapped, whole: a note cut at the figure's edge said half of what it meant
        lines += textwrap.wrap(note, NOTE_WIDTH, subsequent_indent="  ")
    ax.text(0.0, 1.0, "\n".join(lines), va="top", fontsize=7, family="monospace", transform=ax.transAxes,
            parse_math=False)  # fmt: skip
    for i, f in enumerate(outcome.rates):
        ax = fig.add_subplot(2, 3, 4 + i)
        ax.set_title(f"body rate {'xyz'[i]}: K e^(-Ls) / (Ts + 1)", fontsize=9)
        if f is None:
            ax.text(0.5, 0.5, "not identified", ha="center", transform=ax.transAxes)
            continue
        t = np.arange(f.n) * f.ts_s
        w = max(int(span_s / f.ts_s), 10)
        if f.n > w:
            energy = np.convolve(np.abs(np.diff(f.u, prepend=f.u[0])), np.ones(w), mode="valid")
            a = int(np.argmax(energy))
        else:
            a = 0
        sl = slice(a, min(a + w, f.n))
        ax.plot(t[sl], f.y[sl], "C0", lw=1.6, alpha=0.75, label="measured", zorder=2)
        ax.step(t[sl], f.u[sl], where="post", color="C3", lw=0.9, ls=(0, (4, 2)), label="commanded", zorder=3)
        ax.plot(t[sl], f.y_fit[sl], "C3--", lw=1.0, label="model")
        ax.set_xlabel("t in the fitted stretch (s)")
        ax.set_ylabel("rad/s (FLU)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
