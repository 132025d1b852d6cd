"""The ``gameflight`` command line: declarations and one call into the library each.

No mathematics lives here. Heavy modules (numpy, scipy, pymavlink, mavsdk,
matplotlib) are imported inside the commands so ``gameflight --help`` stays
fast. Every :class:`gameflight.errors.GameflightError` is turned into a
message and an exit code in :func:`main`, once.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

app = typer.Typer(
    name="gameflight",
    help="Robust multicopter trajectory tracking by a linear-quadratic differential game (plan, simulate, fly over MAVLink).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _console(stderr: bool = False):
    from rich.console import Console

    return Console(stderr=stderr, highlight=False)


@app.command()
def plan(
    mission: Path = typer.Argument(..., help="Mission YAML file."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Schedule file to write (.npz). Default: beside the mission, MISSION.schedule.npz."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout instead of a table."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Draw gains and nominal inputs to this PNG file."),
) -> None:
    """Load and validate a mission, solve the game Riccati equation, save the gain schedule."""
    from gameflight.app import plan_command

    plan_command(mission=mission, output=output, json_out=json_out, plot=plot, console=_console())


def main() -> None:
    """Console entry point: runs the app and maps gameflight errors to exit codes."""
    from gameflight.errors import GameflightError

    try:
        app(standalone_mode=False)
    except GameflightError as exc:
        _console(stderr=True).print(f"[bold red]error:[/] {exc}", markup=True, highlight=False)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        _console(stderr=True).print("interrupted")
        sys.exit(130)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        sys.exit(1)
    except Exception as exc:  # click usage errors and the like
        import click

        if isinstance(exc, click.ClickException):
            exc.show()
            sys.exit(exc.exit_code)
        raise


if __name__ == "__main__":
    main()
