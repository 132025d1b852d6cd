"""``gameflight campaign``: the declaration of the command, one call into the library, its renderer."""

from __future__ import annotations

from contextlib import nullcontext
from pathlib import Path
from typing import Optional

import typer

from gameflight.cli.console import console, notice_engine_compile


def campaign(
    campaign_file: Path = typer.Argument(
        ...,
        metavar="CAMPAIGN",
        help="Campaign YAML file, or a shipped campaign's name (viviani_uncertain; docs/campaigns.md).",
    ),
    output: Optional[Path] = typer.Option(
        None, "-o", "--output", help="Folder for flights.csv, summary.json and the figures (default: campaign/NAME)."
    ),
    workers: int = typer.Option(2, "--workers", help="Local worker processes (1: in this process)."),
    scheduler: Optional[str] = typer.Option(
        None,
        "--scheduler",
        envvar="GAMEFLIGHT_SCHEDULER",
        help="Run the batches on this Dask distributed scheduler, tcp://HOST:PORT (env GAMEFLIGHT_SCHEDULER; "
        "needs the cluster extra: pip install 'gameflight[cluster]').",
    ),
    connect_timeout: float = typer.Option(
        10.0,
        "--connect-timeout",
        min=0.1,
        max=300.0,
        help="Seconds to try to reach the --scheduler before giving up (exit 3).",
    ),
    resume: bool = typer.Option(
        False, "--resume", help="Continue the results in the output folder (same campaign only): rows present are kept."
    ),
    flights: Optional[int] = typer.Option(
        None, "--flights", help="Fly this many worlds instead of the file's flights (the same first worlds)."
    ),
    batch_size: Optional[int] = typer.Option(
        None, "--batch-size", help="Flights per task instead of the file's batch_size (the rows do not change)."
    ),
    no_figures: bool = typer.Option(False, "--no-figures", help="Do not draw the figures."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout instead of tables."),
) -> None:
    """Fly a Monte Carlo campaign: every controller on every mission in N drawn worlds; stream one row per \
flight to a CSV, summarise per controller (success rate with its confidence interval, error quantiles, the \
worst flights and how to fly them again) and draw the figures."""
    from gameflight.cli.render import campaign_progress, render_campaign
    from gameflight.services.campaign import run_campaign

    out = console()
    notice_engine_compile()
    with nullcontext(None) if json_out else campaign_progress(out, campaign_file.stem) as on_progress:
        outcome = run_campaign(
            campaign_file,
            output=output,
            workers=workers,
            scheduler=scheduler,
            resume=resume,
            flights=flights,
            batch_size=batch_size,
            figures=not no_figures,
            on_progress=on_progress,
            connect_timeout_s=connect_timeout,
        )
    render_campaign(outcome, out, json_out=json_out)
