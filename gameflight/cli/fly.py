"""``gameflight fly``: the declaration of the command and one call into the library."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from gameflight.cli.console import console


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
        console=console(),
    )
