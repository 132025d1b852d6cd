"""``gameflight sweep``: the declaration of the command and one call into the library."""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Tuple

import typer

from gameflight.cli.console import console


def sweep(
    mission: Path = typer.Argument(..., help="Mission YAML file."),
    alphas: Optional[str] = typer.Option(None, "--alpha", help="alpha values: 1e-4,1e-3,1e-2 or logspace:1e-4:1:9 (default: the mission's)."),
    betas: Optional[str] = typer.Option(None, "--beta", help="beta values, same forms, inf allowed (default: the mission's)."),
    seeds: int = typer.Option(1, "--seeds", help="Flights per (alpha, beta), seeds sitl.seed, sitl.seed + 1, ..."),
    disturbance: Optional[str] = typer.Option(None, "--disturbance", help="Override the mission's disturbance (a preset name)."),
    controller: str = typer.Option("game", "--controller", help="game, geometric or cascade."),
    output: Path = typer.Option(Path("sweep"), "-o", "--output", help="Folder for sweep.csv, pareto.png and alpha_beta.png."),
    workers: int = typer.Option(2, "--workers", help="Parallel worker processes."),
    window: Optional[Tuple[float, float]] = typer.Option(None, "--window", help="Score window START END in s (default: sitl.metrics.window_s)."),
    json_out: bool = typer.Option(False, "--json", help="Print the rows as JSON on stdout."),
) -> None:
    """Fly a grid of alpha x beta (x seeds) in parallel; write a CSV, the Pareto front (Fig. 5) and the alpha/beta map (Figs. 6-7)."""
    from gameflight.sim.command import sweep_command

    sweep_command(
        mission=mission,
        alphas=alphas,
        betas=betas,
        seeds=seeds,
        disturbance=disturbance,
        controller=controller,
        output=output,
        workers=workers,
        window=window,
        json_out=json_out,
        console=console(),
    )
