"""Glue for ``gameflight plan``: load, plan, save, show (Rich). No mathematics here."""

from __future__ import annotations

import json
import math
from pathlib import Path

from gameflight.errors import InputError
from gameflight.report import format_beta


def default_schedule_path(mission_path: Path) -> Path:
    return mission_path.with_name(mission_path.stem + ".schedule.npz")


def plan_command(*, mission: Path, output: Path | None, json_out: bool, plot: Path | None, console, margin: bool = False) -> None:
    from gameflight.config.mission import load_mission
    from gameflight.planner import plan

    if output is not None and output.suffix != ".npz":
        raise InputError(f"--output {output}: the schedule file must end in .npz")
    if plot is not None and plot.suffix.lower() != ".png":
        raise InputError(f"--plot {plot}: the figure must be a .png file")
    m = load_mission(mission)
    sched = plan(m)
    out = output or default_schedule_path(mission)
    sched.save(out)
    summary = dict(sched.meta["plan"])
    summary.update({"mission": m.name, "schedule_file": str(out), "vehicle": m.vehicle_config.name})
    if margin:
        from gameflight.planner import critical_beta

        beta_min = critical_beta(m.build_reference(), alpha=m.game.alpha, rate_hz=min(m.rate_hz, 50.0), g=m.g)
        summary["beta_min"] = beta_min
        beta = m.game.beta
        summary["beta_over_beta_min"] = "inf" if math.isinf(beta) else beta / beta_min
    if plot is not None:
        from gameflight.report.plan_plots import plot_schedule

        plot_schedule(sched, plot)
        summary["plot_file"] = str(plot)
    if json_out:
        print(json.dumps(summary, indent=2, sort_keys=True))
        return
    _print_summary(console, summary)


def _print_summary(console, s: dict) -> None:
    from rich.table import Table

    table = Table(title=f"gameflight plan: {s['mission']}", show_header=False, title_justify="left")
    table.add_column("quantity", style="bold")
    table.add_column("value")
    table.add_row("vehicle", s["vehicle"])
    hold = f"terminal hold {s['terminal_hold_s']:.3f} s"
    if s["terminal_hold_s"] > 0:
        hold += f": braking {s['brake_s']:.3f} s + hover {s['terminal_hold_s'] - s['brake_s']:.3f} s"
    table.add_row("horizon", f"{s['horizon_s']:.3f} s (reference {s['reference_end_s']:.3f} s, {hold})")
    table.add_row("samples", f"{s['samples']} at {s['rate_hz']:g} Hz")
    table.add_row("game", f"alpha = {s['alpha']:g}, beta = {format_beta(s['beta'])}, s = 1/alpha - 1/beta = {s['game_weight']:.6g}")
    table.add_row("solvability", s["solvability"])
    if "beta_min" in s:
        ratio = s["beta_over_beta_min"]
        ratio_txt = "inf" if ratio == "inf" else f"{ratio:.3g}"
        table.add_row(
            "solvability limit",
            f"beta can go down to {s['beta_min']:.4g} before the game loses its saddle point on this horizon "
            f"(beta / beta_min = {ratio_txt})",
        )
    rho = s["sampled_loop_radius"]
    loop = f"spectral radius {rho:.4f} at worst (t = {s['sampled_loop_worst_t']:.2f} s) for a {s['rate_hz']:g} Hz zero-order-hold loop"
    loop += " (<= 1: stable)"
    table.add_row("sampled loop", loop)
    table.add_row("solve time", f"{s['solve_time_s'] * 1e3:.1f} ms ({s['substeps']} Magnus step(s) per sample, max cond(X) {s['cond_max']:.3g})")
    table.add_row("gains", f"|K| max {s['gain_max_abs']:.4g}; ||K||_F from {s['gain_norm_min']:.4g} to {s['gain_norm_max']:.4g}")
    table.add_row("P", f"max |P_ij| {s['p_norm_max']:.4g}")
    table.add_row("nominal thrust", f"{s['tau_min_m_s2']:.3f} to {s['tau_max_m_s2']:.3f} m/s^2")
    w = s["omega_max_abs_rad_s"]
    table.add_row("nominal body rates", f"max |w| = {w[0]:.4f}, {w[1]:.4f}, {w[2]:.4f} rad/s (x, y, z)")
    table.add_row("schedule file", s["schedule_file"])
    if "plot_file" in s:
        table.add_row("figure", s["plot_file"])
    console.print(table)
