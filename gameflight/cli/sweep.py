"""``gameflight sweep``: the declaration of the command, one call into the library, its renderer."""

from __future__ import annotations

import math
from contextlib import nullcontext
from pathlib import Path
from typing import Optional

import typer

from gameflight.cli.console import console, notice_engine_compile
from gameflight.errors import InputError


def sweep(
    mission: Path = typer.Argument(..., help="Mission YAML file."),
    alphas: Optional[str] = typer.Option(
        None, "--alpha", help="alpha values: 1e-4,1e-3,1e-2 or logspace:1e-4:1:9 (default: the mission's)."
    ),
    betas: Optional[str] = typer.Option(
        None, "--beta", help="beta values, same forms, inf allowed (default: the mission's)."
    ),
    seeds: int = typer.Option(1, "--seeds", help="Flights per (alpha, beta), seeds sitl.seed, sitl.seed + 1, ..."),
    disturbance: Optional[str] = typer.Option(
        None, "--disturbance", help="Override the mission's disturbance (a preset name)."
    ),
    controller: str = typer.Option("game", "--controller", help="game, geometric or cascade."),
    output: Path = typer.Option(
        Path("sweep"), "-o", "--output", help="Folder for sweep.csv, pareto.png and alpha_beta.png."
    ),
    workers: int = typer.Option(2, "--workers", help="Parallel worker processes."),
    window: Optional[tuple[float, float]] = typer.Option(
        None, "--window", help="Score window START END in s (default: sitl.metrics.window_s)."
    ),
    json_out: bool = typer.Option(False, "--json", help="Print the rows as JSON on stdout."),
    rows: int = typer.Option(
        100, "--rows", help="Rows shown in the table (0: every row); all of them are in sweep.csv.", min=0
    ),
) -> None:
    """Fly a grid of alpha x beta (x seeds) in parallel; write a CSV, the Pareto front (Fig. 5) and the \
alpha/beta map (Figs. 6-7)."""
    from gameflight.cli.render import render_sweep, sweep_progress
    from gameflight.services.sweep import sweep_mission

    alpha_values = parse_values(alphas, "--alpha") if alphas else None
    beta_values = parse_values(betas, "--beta") if betas else None
    out = console()
    notice_engine_compile()
    with nullcontext(None) if json_out else sweep_progress(out, mission.stem) as on_progress:
        outcome = sweep_mission(
            mission,
            alphas=alpha_values,
            betas=beta_values,
            seeds=seeds,
            disturbance=disturbance,
            controller=controller,
            output=output,
            workers=workers,
            window=window,
            on_progress=on_progress,
        )
    render_sweep(outcome, out, json_out=json_out, max_rows=rows)


def parse_values(text: str, option: str) -> list[float]:
    """Parse a list of numbers: ``1e-4,1e-3,1e-2`` or a log range ``logspace:1e-4:1:9``; ``inf`` allowed."""
    text = text.strip()
    try:
        if text.startswith("logspace:"):
            _, lo, hi, n = text.split(":")
            import numpy as np  # here, not at the top: `gameflight --help` stays fast

            return [float(v) for v in np.logspace(math.log10(float(lo)), math.log10(float(hi)), int(n))]
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{option} {text!r}: give numbers separated by commas, or logspace:LOW:HIGH:COUNT") from None
    if not values or any(not (v > 0) for v in values):
        raise InputError(f"{option} {text!r}: every value must be > 0")
    return values
