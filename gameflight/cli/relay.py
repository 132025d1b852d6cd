"""``gameflight relay``: the declaration of the command, one call into the library, and the rendering of
its counters."""

from __future__ import annotations

import json
from typing import Optional

import typer

from gameflight.cli.console import console
from gameflight.cli.tables import emit


def render_start(con, start) -> None:
    """The banner: listen address, forward URL, the faults, the seed and the number of blackouts."""
    o = start.options
    con.print(
        f"relay: {start.listen_host}:{start.listen_port} <-> {start.forward} | "
        f"loss {o.loss:g}, duplicate {o.duplicate:g}, "
        f"reorder {o.reorder:g}, delay {o.delay_ms:g} ms + jitter {o.jitter_ms:g} ms, seed {start.seed}, "
        f"{len(o.blackouts)} blackout(s)"
    )


def render_counters(con, summary: dict) -> None:
    """The counters of both directions as a table (``summary``: ``RelayStats.as_dict()``)."""
    from rich.table import Table

    table = Table(title="relay counters (datagrams)")
    table.add_column("direction")
    names = list(summary["forward"])
    for n in names:
        table.add_column(n.replace("_", " "), justify="right")
    for d in ("forward", "back"):
        table.add_row(d, *(str(summary[d][n]) for n in names))
    emit(con, table)


def relay(
    listen: str = typer.Option(
        ..., "--listen", help="udpin:HOST:PORT to listen on (where the autopilot or simulated vehicle sends)."
    ),
    forward: str = typer.Option(
        ...,
        "--forward",
        help="udpout:HOST:PORT to forward to (where `gameflight fly` listens); replies go back to the listen side.",
    ),
    loss: float = typer.Option(0.0, "--loss", help="Probability that a datagram is dropped (each direction)."),
    duplicate: float = typer.Option(0.0, "--duplicate", help="Probability that a datagram is sent twice."),
    reorder: float = typer.Option(
        0.0, "--reorder", help="Probability that a datagram is held back behind the next one."
    ),
    delay_ms: float = typer.Option(0.0, "--delay-ms", help="Fixed delay added to every datagram (ms)."),
    jitter_ms: float = typer.Option(0.0, "--jitter-ms", help="Uniform random extra delay, 0 to this (ms)."),
    blackout: Optional[list[str]] = typer.Option(
        None,
        "--blackout",
        help=(
            "START:DURATION[:forward|back|both[:MSG_IDS]] s after the first datagram: "
            "drop that direction (or only those MAVLink message ids). Repeatable."
        ),
    ),
    origin: str = typer.Option(
        "first",
        "--origin",
        help="Time origin of --blackout: first (the first datagram) or offboard (the first PX4 heartbeat in OFFBOARD).",
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of the fault draws."),
    duration: Optional[float] = typer.Option(
        None, "--duration", help="Stop after this many seconds (default: until Ctrl-C or SIGTERM)."
    ),
    json_out: bool = typer.Option(False, "--json", help="Print the counters as JSON on stdout at the end."),
) -> None:
    """A lossy UDP relay between `fly` and an autopilot: loss, duplication, reordering, delay jitter, blackouts \
(docs/safety.md)."""
    from gameflight.services.relay import run_relay

    con = console()
    stats = run_relay(
        listen=listen,
        forward=forward,
        loss=loss,
        duplicate=duplicate,
        reorder=reorder,
        delay_ms=delay_ms,
        jitter_ms=jitter_ms,
        blackout=blackout,
        origin=origin,
        seed=seed,
        duration=duration,
        on_start=None if json_out else (lambda start: render_start(con, start)),
    )
    summary = stats.as_dict()
    if json_out:
        print(json.dumps(summary, sort_keys=True))
    else:
        render_counters(con, summary)
