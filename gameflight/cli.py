"""The ``gameflight`` command line: declarations and one call into the library each.

No mathematics lives here. Heavy modules (numpy, scipy, pymavlink, mavsdk,
matplotlib) are imported inside the commands so ``gameflight --help`` stays
fast. Every :class:`gameflight.errors.GameflightError` is turned into a
message and an exit code in :func:`main`, once.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional, Tuple

import typer

app = typer.Typer(
    name="gameflight",
    help="Robust multicopter trajectory tracking by a linear-quadratic differential game (plan, simulate, fly over MAVLink).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """Plan, simulate and fly robust trajectory tracking (the paper's LQ game against nature)."""


def _console(stderr: bool = False):
    from rich.console import Console

    return Console(stderr=stderr, highlight=False)


@app.command()
def plan(
    mission: Path = typer.Argument(..., help="Mission YAML file."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Schedule file to write (.npz). Default: beside the mission, MISSION.schedule.npz."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout instead of a table."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Draw gains and nominal inputs to this PNG file."),
    margin: bool = typer.Option(False, "--margin", help="Also find the smallest beta that keeps a saddle point on this horizon (bisection, a few seconds)."),
) -> None:
    """Load and validate a mission, solve the game Riccati equation, save the gain schedule."""
    from gameflight.app import plan_command

    plan_command(mission=mission, output=output, json_out=json_out, plot=plot, margin=margin, console=_console())


@app.command()
def fly(
    mission: Path = typer.Argument(..., help="Mission YAML file."),
    connection: str = typer.Option(..., "--connection", "-c", help="MAVLink URL of the autopilot: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial device."),
    schedule: Optional[Path] = typer.Option(None, "--schedule", help="Gain schedule (.npz from `gameflight plan`); default: plan the mission now."),
    arm: bool = typer.Option(False, "--arm", help="Arm the vehicle (otherwise wait for it to be armed)."),
    land: bool = typer.Option(False, "--land", help="Land at the end instead of switching to Hold."),
    pose: Optional[str] = typer.Option(None, "--pose", help="Pose source: mavlink (default), udp://HOST:PORT, mocap:TYPE://HOST (docs/pose-feed.md)."),
    backend: str = typer.Option("pymavlink", "--backend", help="pymavlink or mavsdk (MAVSDK's Offboard plugin)."),
    log_dir: Optional[Path] = typer.Option(None, "--log-dir", help="Folder for flight.tlog, flight.csv, summary.json (default: flights/MISSION-TIME/)."),
    rate: Optional[float] = typer.Option(None, "--rate", help="Control loop rate in Hz (default: the mission's rate_hz; up to 1000)."),
    hold_s: Optional[float] = typer.Option(None, "--hold-s", help="Seconds to keep commanding the final point after the schedule ends."),
    heartbeat_timeout: Optional[float] = typer.Option(None, "--heartbeat-timeout", help="Seconds to wait for the autopilot's first heartbeat (default: fly.connect_timeout_s)."),
    no_dashboard: bool = typer.Option(False, "--no-dashboard", help="No live dashboard (also off when not on a terminal)."),
    signing_key: Optional[Path] = typer.Option(None, "--signing-key", help="MAVLink 2 signing key file (32 raw bytes or 64 hex characters): sign what is sent, drop unsigned input (docs/safety.md)."),
) -> None:
    """Fly the mission's schedule on a PX4 autopilot over MAVLink offboard (body rates + thrust)."""
    from gameflight.flight.command import fly_command

    fly_command(
        mission=mission,
        connection=connection,
        schedule=schedule,
        arm=arm,
        land=land,
        pose=pose,
        backend=backend,
        log_dir=log_dir,
        rate=rate,
        hold_s=hold_s,
        heartbeat_timeout=heartbeat_timeout,
        no_dashboard=no_dashboard,
        signing_key=signing_key,
        console=_console(),
    )


@app.command()
def sitl(
    mission: Path = typer.Argument(..., help="Mission YAML file."),
    controller: str = typer.Option("game", "--controller", help="game (eq. 23), geometric (Lee 2010) or cascade (PX4-style)."),
    disturbance: Optional[str] = typer.Option(None, "--disturbance", help="Override the mission's disturbance: none, drag, rate_bias, paper (drag + 10 % rate bias), wind, thrust_bias."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout instead of a table."),
    log: Optional[Path] = typer.Option(None, "--log", help="Write the flight to this CSV log (docs/flight-log.md)."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Draw the 3D path and the errors to this PNG file."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Seed of gusts and sensor noise (default: sitl.seed of the mission)."),
    alpha: Optional[float] = typer.Option(None, "--alpha", help="Override the mission's alpha (control penalty)."),
    beta: Optional[float] = typer.Option(None, "--beta", help="Override the mission's beta (disturbance penalty; inf allowed)."),
    window: Optional[Tuple[float, float]] = typer.Option(None, "--window", help="Score window START END in s (default: sitl.metrics.window_s, 6 s to 2 s before the end)."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Flight length in s (default: the schedule's horizon)."),
    schedule: Optional[Path] = typer.Option(None, "--schedule", help="Fly this planned schedule (.npz) instead of planning the mission now."),
    mavlink: Optional[str] = typer.Option(None, "--mavlink", help="Serve the simulated vehicle as a PX4-like autopilot on this MAVLink URL instead (for `gameflight fly`)."),
    hover_throttle: Optional[float] = typer.Option(None, "--hover-throttle", help="With --mavlink: the simulated vehicle's TRUE hover throttle (default: the vehicle file's), to test a thrust-model mismatch."),
    signing_key: Optional[str] = typer.Option(None, "--signing-key", help="With --mavlink: MAVLink 2 signing key (64 hex digits or a passphrase); unsigned input is then dropped."),
) -> None:
    """Fly the mission in the built-in plant (eq. 1, RK4 at 1 kHz) faster than real time and print the scores."""
    if mavlink is not None:  # real time behind MAVLink 2 until --duration, Ctrl-C or SIGTERM
        from gameflight.link.vehicle_sim import serve_command

        serve_command(mission=mission, url=mavlink, console=_console(), disturbance=disturbance, seed=seed,
                      duration=duration, true_hover_throttle=hover_throttle, signing_key=signing_key)
        return
    from gameflight.sim.command import sitl_command

    sitl_command(
        mission=mission,
        controller=controller,
        disturbance=disturbance,
        json_out=json_out,
        log=log,
        plot=plot,
        seed=seed,
        alpha=alpha,
        beta=beta,
        window=window,
        duration=duration,
        schedule=schedule,
        mavlink=mavlink,
        console=_console(),
    )


@app.command()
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
        console=_console(),
    )


@app.command()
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
                  jitter_ms=jitter_ms, blackout=blackout, origin=origin, seed=seed, duration=duration, json_out=json_out, console=_console())


def main() -> None:
    """Console entry point: runs the app and maps gameflight errors to exit codes.

    Exit codes: 0 done, 1 unexpected error, 2 bad input (usage, mission, vehicle,
    reference, game), 3 link problem, 4 flight ended by a failsafe, 130 interrupted.
    """
    from gameflight.errors import GameflightError

    try:
        rc = app(standalone_mode=False)  # click returns a typer.Exit's code instead of exiting
    except GameflightError as exc:
        _console(stderr=True).print(f"[bold red]error:[/] {exc}", markup=True, highlight=False)
        sys.exit(exc.exit_code)
    except (KeyboardInterrupt, typer.Abort):  # click turns Ctrl-C into Abort
        _console(stderr=True).print("interrupted")
        sys.exit(130)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.TyperException as exc:  # usage errors (unknown option, missing argument, ...)
        exc.show()
        sys.exit(getattr(exc, "exit_code", 2))
    sys.exit(rc if isinstance(rc, int) else 0)


if __name__ == "__main__":
    main()
