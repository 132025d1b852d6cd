"""Glue for ``gameflight sitl`` and ``gameflight sweep``: load, plan, fly, show (Rich). No mathematics here."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Optional

from gameflight.errors import InputError

__all__ = ["sitl_command", "sweep_command", "with_game", "parse_values"]


def with_game(mission, alpha: float | None = None, beta: float | None = None):
    """The mission with alpha and/or beta replaced (validated like the file)."""
    if alpha is None and beta is None:
        return mission
    from pydantic import ValidationError

    from gameflight.config.mission import GameSpec

    a = mission.game.alpha if alpha is None else alpha
    b = mission.game.beta if beta is None else beta
    try:
        game = GameSpec(alpha=a, beta=b)
    except ValidationError as exc:
        raise InputError(f"--alpha/--beta: {exc.errors(include_url=False)[0]['msg']} (alpha = {a}, beta = {b})") from None
    return mission.model_copy(update={"game": game})


def _check_suffix(path: Optional[Path], suffix: str, option: str) -> None:
    if path is not None and path.suffix.lower() != suffix:
        raise InputError(f"{option} {path}: the file must end in {suffix}")


def _sitl_with_seed(mission, seed: Optional[int]):
    if seed is None:
        return mission.sitl
    if seed < 0:
        raise InputError(f"--seed {seed}: must be >= 0")
    return mission.sitl.model_copy(update={"seed": int(seed)})


def sitl_command(
    *,
    mission: Path,
    controller: str = "game",
    disturbance: Optional[str] = None,
    json_out: bool = False,
    log: Optional[Path] = None,
    plot: Optional[Path] = None,
    seed: Optional[int] = None,
    alpha: Optional[float] = None,
    beta: Optional[float] = None,
    window: Optional[tuple[float, float]] = None,
    duration: Optional[float] = None,
    schedule: Optional[Path] = None,
    mavlink: Optional[str] = None,
    console,
) -> None:
    """``gameflight sitl MISSION``: fly the mission in the built-in plant and print the scores.

    With ``mavlink`` the simulated PX4 vehicle of :mod:`gameflight.link.vehicle_sim`
    is served on that URL instead (the CLI calls it directly with its extra options).
    """
    if mavlink is not None:
        from gameflight.link.vehicle_sim import serve_command

        serve_command(mission=mission, url=mavlink, console=console, disturbance=disturbance, seed=seed, duration=duration)
        return
    _check_suffix(log, ".csv", "--log")
    _check_suffix(plot, ".png", "--plot")
    if controller not in ("game", "geometric", "cascade"):
        raise InputError(f"--controller {controller!r}: choose game, geometric or cascade")
    if duration is not None and not duration > 0:
        raise InputError(f"--duration {duration}: must be > 0 s")
    from gameflight.core.schedule import Schedule
    from gameflight.config.mission import load_mission
    from gameflight.planner import plan
    from gameflight.config.disturbance import preset
    from gameflight.sim.flight import make_controller, simulate

    if disturbance is not None:
        preset(disturbance)  # fail early on a bad name
    m = with_game(load_mission(mission), alpha, beta)
    if schedule is not None:
        if alpha is not None or beta is not None:
            raise InputError("--schedule flies a planned schedule: --alpha/--beta cannot change it")
        sched = Schedule.load(schedule)
        planned_for = sched.meta.get("mission_sha256")
        if planned_for is not None and planned_for != m.source_sha256:
            raise InputError(f"schedule {schedule} was planned for another version of the mission (plan it again)")
    else:
        sched = plan(m)
    sitl = _sitl_with_seed(m, seed)
    ctrl = make_controller(controller, sched, m)

    if json_out:
        result = simulate(m, sched, ctrl, duration=duration, disturbance=disturbance, sitl=sitl)
    else:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        with Progress(
            TextColumn("[bold]sitl[/] {task.description}"),
            BarColumn(),
            TextColumn("{task.completed:.1f}/{task.total:.1f} s simulated"),
            TimeElapsedColumn(),
            console=console,
            transient=True,
        ) as bar:
            task = bar.add_task(f"{m.name} ({controller})", total=float(duration or sitl.duration_s or sched.horizon))

            def progress(t_sim, total):
                bar.update(task, completed=t_sim)

            result = simulate(m, sched, ctrl, duration=duration, disturbance=disturbance, sitl=sitl, progress=progress)
    summary = result.summary(window=window)
    out = summary.as_dict()
    out.update(
        {
            "mission": m.name,
            "controller": controller,
            "alpha": m.game.alpha,
            "beta": "inf" if math.isinf(m.game.beta) else m.game.beta,
            "disturbance": result.meta["disturbance"],
            "seed": sitl.seed,
            "rate_hz": result.meta["rate_hz"],
            "physics_rate_hz": result.meta["physics_rate_hz"],
            "wall_time_s": result.wall_time_s,
            "speed_vs_real_time": summary.duration_s / result.wall_time_s if result.wall_time_s > 0 else None,
            "saturation_by_channel_s": result.saturation_time_by_channel(),
        }
    )
    if log is not None:
        from gameflight.sim.log import write_flight_log

        write_flight_log(result, log)
        out["log_file"] = str(log)
    if plot is not None:
        from gameflight.report.flight_plots import plot_flight

        plot_flight(result, plot, window=summary.window_s)
        out["plot_file"] = str(plot)
    if json_out:
        print(json.dumps(out, indent=2, sort_keys=True))
        return
    _print_sitl(console, out)


def _print_sitl(console, s: dict) -> None:
    from rich.table import Table

    table = Table(title=f"gameflight sitl: {s['mission']}", show_header=False, title_justify="left")
    table.add_column("quantity", style="bold")
    table.add_column("value")
    beta = s["beta"]
    table.add_row("controller", f"{s['controller']} (alpha = {s['alpha']:g}, beta = {beta if beta == 'inf' else format(beta, 'g')})")
    table.add_row("disturbance", s["disturbance"])
    table.add_row("flight", f"{s['duration_s']:.2f} s at {s['rate_hz']:g} Hz, plant RK4 at {s['physics_rate_hz']:g} Hz, "
                  f"{s['wall_time_s']:.2f} s wall ({s['speed_vs_real_time']:.0f}x real time)")
    a, b = s["window_s"]
    table.add_row("ISE", f"{s['ise_m2s']:.4f} m^2 s")
    table.add_row("control effort", f"{s['effort']:.4g} (integral of u^T u, u = U - U*)")
    table.add_row(f"position error [{a:g}, {b:g}] s", f"RMS {s['rms_error_m'] * 100:.3f} cm, max {s['max_error_m'] * 100:.3f} cm")
    table.add_row(f"yaw error [{a:g}, {b:g}] s", f"max {s['max_yaw_error_deg']:.4f} deg")
    conv = s["convergence_time_s"]
    tol = s["convergence_tol_m"] * 100
    table.add_row("convergence", f"{conv:.2f} s (error < {tol:g} cm from then on)" if conv is not None else f"never below {tol:g} cm")
    sat = s["saturation_by_channel_s"]
    busy = ", ".join(f"{k} {v:.3f} s" for k, v in sat.items() if v > 0) or "none"
    table.add_row("time in saturation", f"{s['saturation_time_s']:.3f} s ({busy})")
    table.add_row("final error", f"{s['final_error_m'] * 100:.3f} cm")
    if "log_file" in s:
        table.add_row("log", s["log_file"])
    if "plot_file" in s:
        table.add_row("figure", s["plot_file"])
    console.print(table)


def parse_values(text: str, option: str) -> list[float]:
    """Parse a list of numbers: ``1e-4,1e-3,1e-2`` or a log range ``logspace:1e-4:1:9``; ``inf`` allowed."""
    text = text.strip()
    try:
        if text.startswith("logspace:"):
            _, lo, hi, n = text.split(":")
            import numpy as np

            return [float(v) for v in np.logspace(math.log10(float(lo)), math.log10(float(hi)), int(n))]
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{option} {text!r}: give numbers separated by commas, or logspace:LOW:HIGH:COUNT") from None
    if not values or any(not (v > 0) for v in values):
        raise InputError(f"{option} {text!r}: every value must be > 0")
    return values


def sweep_command(
    *,
    mission: Path,
    alphas: Optional[str],
    betas: Optional[str],
    seeds: int = 1,
    disturbance: Optional[str] = None,
    controller: str = "game",
    output: Path,
    workers: int = 2,
    window: Optional[tuple[float, float]] = None,
    json_out: bool = False,
    console,
) -> None:
    """``gameflight sweep MISSION``: fly a grid of alpha x beta (x seeds) in parallel, write CSV + figures."""
    from gameflight.config.mission import load_mission
    from gameflight.sim.sweep import SweepSpec, run_sweep, write_sweep_csv

    m = load_mission(mission)
    alpha_list = parse_values(alphas, "--alpha") if alphas else [m.game.alpha]
    beta_list = parse_values(betas, "--beta") if betas else [m.game.beta]
    if seeds < 1:
        raise InputError(f"--seeds {seeds}: at least 1")
    if workers < 1:
        raise InputError(f"--workers {workers}: at least 1")
    spec = SweepSpec(
        mission_path=str(Path(mission).resolve()),
        alphas=tuple(alpha_list),
        betas=tuple(beta_list),
        seeds=tuple(range(m.sitl.seed, m.sitl.seed + seeds)),
        disturbance=disturbance,
        controller=controller,
        window_s=tuple(window) if window is not None else None,
    )
    output.mkdir(parents=True, exist_ok=True)
    if json_out:
        rows = run_sweep(spec, workers=workers)
    else:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        with Progress(
            TextColumn("[bold]sweep[/] " + m.name), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=console, transient=True
        ) as bar:
            task = bar.add_task("flights", total=spec.size)
            rows = run_sweep(spec, workers=workers, progress=lambda done, total: bar.update(task, completed=done))
    csv_path = write_sweep_csv(rows, output / "sweep.csv")
    from gameflight.report.flight_plots import plot_sweep

    figures = plot_sweep(rows, output)
    ok = [r for r in rows if r["status"] == "ok"]
    out = {
        "mission": m.name,
        "flights": len(rows),
        "ok": len(ok),
        "refused": len(rows) - len(ok),
        "csv_file": str(csv_path),
        "figures": [str(f) for f in figures],
        "wall_time_s": sum(r.get("wall_time_s", 0.0) for r in rows),
    }
    if json_out:
        out["rows"] = rows
        print(json.dumps(out, indent=2, sort_keys=True, default=str))
        return
    from rich.table import Table

    table = Table(title=f"gameflight sweep: {m.name} ({len(ok)} of {len(rows)} flights flown)", title_justify="left")
    for col in ("alpha", "beta", "seed", "status", "ISE m^2 s", "effort", "max err cm", "max yaw deg"):
        table.add_column(col)
    for r in rows[:40]:
        if r["status"] == "ok":
            table.add_row(f"{r['alpha']:g}", f"{r['beta']:g}", str(r["seed"]), "ok", f"{r['ise_m2s']:.4f}", f"{r['effort']:.4g}",
                          f"{r['max_error_m'] * 100:.3f}", f"{r['max_yaw_error_deg']:.4f}")
        else:
            table.add_row(f"{r['alpha']:g}", f"{r['beta']:g}", str(r["seed"]), f"[red]{r['status']}[/]", "", "", "", "")
    console.print(table)
    if len(rows) > 40:
        console.print(f"({len(rows) - 40} more rows in {csv_path})")
    console.print(f"CSV: {csv_path}; figures: {', '.join(out['figures']) or 'none'}")
