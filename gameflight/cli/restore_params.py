"""``gameflight restore-params``: the declaration of the command, one call into the library
(:func:`gameflight.services.restore_params.restore_params`), and its lines."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from gameflight.cli.console import console as make_console


def restore_params(
    connection: str = typer.Option(
        ...,
        "--connection",
        "-c",
        help="MAVLink URL of the autopilot: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial device.",
    ),
    heartbeat_timeout: float = typer.Option(
        10.0, "--heartbeat-timeout", help="Seconds to wait for an autopilot that answers."
    ),
    signing_key: Optional[Path] = typer.Option(
        None, "--signing-key", help="MAVLink 2 signing key file, as for fly (docs/safety.md)."
    ),
) -> None:
    """Put back the parameters a killed `gameflight fly` left changed on the vehicle (docs/safety.md)."""
    from gameflight.services.restore_params import restore_params as run

    console = make_console()

    def event(level: str, text: str) -> None:
        console.print(f"warning: {text}" if level == "warning" else text)

    result = run(connection, heartbeat_timeout_s=heartbeat_timeout, signing_key=signing_key, on_event=event)
    if result.restored:
        names = ", ".join(f"{name} = {value:g}" for name, value in result.restored)
        console.print(f"restored on {result.vehicle}: {names}")
    elif result.had_record:
        console.print(f"nothing needed restoring on {result.vehicle}; {result.record_path} removed")
