"""``gameflight relay``: the declaration of the command and one call into the library."""

from __future__ import annotations

from typing import Optional

import typer

from gameflight.cli.console import console


def relay(
    listen: str = typer.Option(..., "--listen", help="udpin:HOST:PORT to listen on (where the autopilot or simulated vehicle sends)."),
    forward: str = typer.Option(..., "--forward", help="udpout:HOST:PORT to forward to (where `gameflight fly` listens); replies go back to the listen side."),
    loss: float = typer.Option(0.0, "--loss", help="Probability that a datagram is dropped (each direction)."),
    duplicate: float = typer.Option(0.0, "--duplicate", help="Probability that a datagram is sent twice."),
    reorder: float = typer.Option(0.0, "--reorder", help="Probability that a datagram is held back behind the next one."),
    delay_ms: float = typer.Option(0.0, "--delay-ms", help="Fixed delay added to every datagram (ms)."),
    jitter_ms: float = typer.Option(0.0, "--jitter-ms", help="Uniform random extra delay, 0 to this (ms)."),
    blackout: Optional[list[str]] = typer.Option(None, "--blackout", help="START:DURATION[:forward|back|both[:MSG_IDS]] s after the first datagram: drop that direction (or only those MAVLink message ids). Repeatable."),
    origin: str = typer.Option("first", "--origin", help="Time origin of --blackout: first (the first datagram) or offboard (the first PX4 heartbeat in OFFBOARD)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the fault draws."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Stop after this many seconds (default: until Ctrl-C or SIGTERM)."),
    json_out: bool = typer.Option(False, "--json", help="Print the counters as JSON on stdout at the end."),
) -> None:
    """A lossy UDP relay between `fly` and an autopilot: loss, duplication, reordering, delay jitter, blackouts (docs/safety.md)."""
    from gameflight.link.relay import relay_command

    relay_command(listen=listen, forward=forward, loss=loss, duplicate=duplicate, reorder=reorder, delay_ms=delay_ms,
                  jitter_ms=jitter_ms, blackout=blackout, origin=origin, seed=seed, duration=duration, json_out=json_out, console=console())
