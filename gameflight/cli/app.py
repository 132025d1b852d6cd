"""The ``gameflight`` Typer application: the commands of :mod:`gameflight.cli` registered, and :func:`main`.

No mathematics lives here. Heavy modules (numpy, scipy, pymavlink, mavsdk,
matplotlib) are imported inside the commands so ``gameflight --help`` stays
fast. Every :class:`gameflight.errors.GameflightError` is turned into a
message and an exit code in :func:`main`, once.
"""

from __future__ import annotations

import sys

import typer

from gameflight.cli import campaign, fly, missions, plan, relay, report, restore_params, sitl, sweep
from gameflight.cli.console import console, styled
from gameflight.errors import GameflightError

app = typer.Typer(
    name="gameflight",
    help=(
        "Robust multicopter trajectory tracking by a linear-quadratic differential game "
        "(plan, simulate, fly over MAVLink)."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # help texts are plain text: "pip install 'gameflight[cluster]'" must print its brackets, not be read as Rich
    # markup (which swallowed "[cluster]")
    rich_markup_mode=None,
)


def _print_version(value: bool) -> None:
    if value:
        from gameflight import __version__

        console().print(f"gameflight {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", help="Print the version and exit.", is_eager=True, callback=_print_version
    ),
) -> None:
    """Plan, simulate and fly robust trajectory tracking (the paper's LQ game against nature)."""


app.command()(plan.plan)
app.command()(fly.fly)
app.command()(sitl.sitl)
app.command()(sweep.sweep)
app.command()(campaign.campaign)
app.command()(relay.relay)
app.command()(report.report)
app.command()(report.identify)
app.command()(missions.missions)
app.command(name="restore-params")(restore_params.restore_params)


def main() -> None:
    """Console entry point: runs the app and maps gameflight errors to exit codes.

    Exit codes: 0 done, 1 unexpected error, 2 bad input (usage, mission, vehicle,
    reference, game), 3 link problem, 4 flight ended by a failsafe, 130 interrupted.
    """
    try:
        rc = app(standalone_mode=False)  # click returns a typer.Exit's code instead of exiting
    except GameflightError as exc:
        console(stderr=True).print(styled(("error:", "bold red"), f" {exc}"))
        sys.exit(exc.exit_code)
    except (KeyboardInterrupt, typer.Abort):  # click turns Ctrl-C into Abort
        console(stderr=True).print("interrupted")
        sys.exit(130)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.TyperException as exc:  # usage errors (unknown option, missing argument, ...)
        exc.show()
        sys.exit(getattr(exc, "exit_code", 2))
    sys.exit(rc if isinstance(rc, int) else 0)
