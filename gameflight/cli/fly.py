"""``gameflight fly``: the declaration of the command, one call into the library
(:func:`gameflight.services.fly.fly`), and its rendering: the set-up messages, the live
dashboard (:mod:`gameflight.cli.fly_dashboard`) or one line per phase, the summary table.

Exit codes are those of :mod:`gameflight.services.fly` (mapped once in :func:`gameflight.cli.app.main`).
"""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import Optional

import typer

from gameflight.cli.console import console as make_console


def fly(
    mission: Path = typer.Argument(..., help="Mission YAML file."),
    connection: str = typer.Option(
        ...,
        "--connection",
        "-c",
        help="MAVLink URL of the autopilot: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a "
        "serial device /dev/ttyACM0:57600; MAVSDK's udp://:14540, udpin://, udpout://, tcpout://, tcpin://, "
        "serial:// too.",
    ),
    schedule: Optional[Path] = typer.Option(
        None, "--schedule", help="Gain schedule (.npz from `gameflight plan`); default: plan the mission now."
    ),
    force_schedule: bool = typer.Option(
        False,
        "--force-schedule",
        help="Fly a --schedule not planned for this mission (hash, vehicle, horizon, rate, reference box); "
        "the vehicle's limits are still checked (docs/safety.md).",
    ),
    arm: bool = typer.Option(False, "--arm", help="Arm the vehicle (otherwise wait for it to be armed)."),
    land: bool = typer.Option(
        False, "--land", help="After the calm end, the autopilot's Land (descent and disarm) instead of Hold."
    ),
    entry: Optional[str] = typer.Option(
        None,
        "--entry",
        help="plan: join the measured state to the reference by a planned take-off or join (default, fly.entry); "
        "none: the paper's step start (default with --schedule).",
    ),
    max_entry_distance: Optional[float] = typer.Option(
        None,
        "--max-entry-distance",
        help="With --entry plan: refuse to start (exit 2, nothing armed) farther than this from the reference's "
        "start, m (default fly.entry.max_distance_m, 5 m).",
    ),
    pose: Optional[str] = typer.Option(
        None, "--pose", help="Pose source: mavlink (default), udp://HOST:PORT, mocap:TYPE://HOST (docs/pose-feed.md)."
    ),
    backend: str = typer.Option("pymavlink", "--backend", help="pymavlink or mavsdk (MAVSDK's Offboard plugin)."),
    autopilot: str = typer.Option(
        "auto", "--autopilot", help="auto (from the heartbeat), px4 or ardupilot (docs/ardupilot.md)."
    ),
    set_params: bool = typer.Option(
        False,
        "--set-params",
        help="Set the parameters the flight needs (ArduPilot: GUID_OPTIONS bit 3), restore them at the end.",
    ),
    log_dir: Optional[Path] = typer.Option(
        None,
        "--log-dir",
        help="Folder for flight.tlog, flight.csv, summary.json (default: flights/MISSION-UTCTIME-RANDOM/, e.g. "
        "flights/viviani-20260101T120000Z-k3j9x_2q/).",
    ),
    rate: Optional[float] = typer.Option(
        None, "--rate", help="Control loop rate in Hz (default: the mission's rate_hz; up to 1000)."
    ),
    hold_s: Optional[float] = typer.Option(
        None, "--hold-s", help="Seconds to keep commanding the final point after the schedule ends."
    ),
    heartbeat_timeout: Optional[float] = typer.Option(
        None,
        "--heartbeat-timeout",
        help="Seconds to wait for the autopilot's first heartbeat (default: fly.connect_timeout_s).",
    ),
    plot: bool = typer.Option(
        False, "--plot", help="After the flight, write the report (figures and report.html) into FOLDER/report."
    ),
    no_dashboard: bool = typer.Option(
        False, "--no-dashboard", help="No live dashboard (also off when not on a terminal)."
    ),
    json_out: bool = typer.Option(
        False,
        "--json",
        help="Print the summary (summary.json's content) as JSON on stdout; the set-up and phase lines go to "
        "stderr, no dashboard.",
    ),
    signing_key: Optional[Path] = typer.Option(
        None,
        "--signing-key",
        help=(
            "MAVLink 2 signing key file (32 raw bytes or 64 hex characters): "
            "sign what is sent, drop unsigned input (docs/safety.md)."
        ),
    ),
) -> None:
    """Fly the mission's schedule on PX4 (OFFBOARD) or ArduCopter (GUIDED) over MAVLink (body rates + thrust)."""
    from gameflight.cli.fly_render import FlyRenderer
    from gameflight.services.fly import fly as fly_flight
    from gameflight.services.fly import prepare_flight

    console = make_console(stderr=json_out)  # with --json, stdout carries the JSON alone
    setup = prepare_flight(
        mission,
        connection=connection,  # checked first: a bad URL or a missing serial device before any planning
        schedule_path=schedule,
        force_schedule=force_schedule,
        pose=pose,
        rate=rate,
        hold_s=hold_s,
        land=land,
        log_dir=log_dir,
        backend=backend,
        signing_key=signing_key,
        autopilot=autopilot,
        set_params=set_params,
        entry=entry,
        max_entry_distance=max_entry_distance,
    )
    render = FlyRenderer(console, setup, dashboard=not no_dashboard and not json_out and console.is_terminal)
    _sigterm_interrupts()
    render.start()
    result = fly_flight(
        setup, connection, arm=arm, heartbeat_timeout=heartbeat_timeout, on_event=render.event, live=render.live
    )
    if json_out:
        import json

        print(json.dumps(result.summary, indent=2, sort_keys=True, default=str))
    else:
        render.summary(result.summary)
    if plot:  # the same figures as `gameflight report FOLDER --html`
        from gameflight.services.report import build_report

        made = build_report(setup.log_dir, html=True)
        console.print(f"report: {made.html_path} ({', '.join(made.figures)})")
    error = result.failsafe_error()
    if error is not None:
        raise error


def _sigterm_interrupts() -> None:
    """Until the flight loop takes the signals over, SIGTERM interrupts like Ctrl-C (nothing commanded yet)."""
    if threading.current_thread() is not threading.main_thread():
        return

    def _raise(_signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _raise)
