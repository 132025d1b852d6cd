"""``gameflight fly``: glue between the command line and the flight session (Rich output here only).

Exit codes (mapped once in :func:`gameflight.cli.main`): 0 the schedule was
flown and the autopilot took over (Hold or Land); 2 bad input (mission,
schedule, options); 3 link problems (no heartbeat, no MPC_THR_HOVER, a pose
source that cannot open); 4 a failsafe ended the flight, Ctrl-C and SIGTERM
included (the vehicle was told to hold once offboard had been asked; an
interruption during the set-up commands nothing; see docs/flying.md).
"""

from __future__ import annotations

import json
import time
from datetime import datetime, timezone
from pathlib import Path

from gameflight.errors import FlightAborted, InputError, LinkError

__all__ = ["fly_command", "prepare_flight", "FlightSetup"]


class FlightSetup:
    """Everything resolved before a flight: mission, schedule, config, log paths."""

    def __init__(self, mission, schedule, config, log_dir: Path):
        self.mission, self.schedule, self.config, self.log_dir = mission, schedule, config, log_dir
        self.tlog_path = log_dir / "flight.tlog"
        self.csv_path = log_dir / "flight.csv"
        self.summary_path = log_dir / "summary.json"


_OPTION_OF_FIELD = {"rate_hz": "--rate", "hold_s": "--hold-s", "pose": "--pose", "end_action": "--land"}


def flight_config(mission, *, pose=None, rate=None, hold_s=None, land=False):
    """The mission's ``fly:`` section with the command-line overrides, validated (:class:`InputError` by field)."""
    from pydantic import ValidationError

    from gameflight.config.fly import FlyConfig
    from gameflight.config.fly import parse_pose_spec

    merged = mission.fly.model_dump()
    for key, value in (("pose", pose), ("rate_hz", rate), ("hold_s", hold_s)):
        if value is not None:
            merged[key] = value
    if land:
        merged["end_action"] = "land"
    if merged.get("rate_hz") is None:
        merged["rate_hz"] = float(mission.rate_hz)
    try:
        config = FlyConfig.model_validate(merged)
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            field = ".".join(str(x) for x in err["loc"])
            option = _OPTION_OF_FIELD.get(field)
            msg = err["msg"].removeprefix("Value error, ")
            lines.append(f"fly.{field}{f' ({option})' if option else ''}: {msg}")
        raise InputError("; ".join(lines)) from None
    parse_pose_spec(config.pose)  # a malformed --pose is an input error, before anything is opened
    return config


def prepare_flight(mission_path, *, schedule_path=None, pose=None, rate=None, hold_s=None, land=False, log_dir=None) -> FlightSetup:
    """Load the mission, check the options, load or plan the schedule, make the log folder."""
    from gameflight.config.mission import load_mission

    mission = load_mission(mission_path)
    config = flight_config(mission, pose=pose, rate=rate, hold_s=hold_s, land=land)
    if schedule_path is not None:
        from gameflight.core.schedule import Schedule

        schedule = Schedule.load(schedule_path)
        want = mission.source_sha256
        got = schedule.meta.get("mission_sha256")
        if want and got and got != want:
            raise InputError(f"schedule {schedule_path} was planned for another version of the mission (plan it again)")
    else:
        from gameflight.planner import plan

        schedule = plan(mission)
    if log_dir is None:
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        log_dir = Path("flights") / f"{mission.name}-{stamp}"
    log_dir = Path(log_dir)
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the log folder {log_dir}: {exc.strerror}") from None
    return FlightSetup(mission, schedule, config, log_dir)


def _open_pose_source(config, mavlink_pose_mode):
    return config.build_pose_source(mavlink_pose_mode)


def _fly_pymavlink(setup: FlightSetup, connection: str, *, arm: bool, heartbeat_timeout, dashboard, console):
    from gameflight.core.controller import GameController
    from gameflight.flight.autopilot import TELEMETRY_MESSAGES, AutopilotLink
    from gameflight.flight.failsafe import FailsafeMonitor, SetpointShaper
    from gameflight.pose.mavlink import MavlinkPoseSource
    from gameflight.flight.session import FLY_EXTRA_COLUMNS, Session, run_flight
    from gameflight.link import px4
    from gameflight.link.connection import MavConnection
    from gameflight.sim.log import CsvLogWriter

    cfg, mission = setup.config, setup.mission
    vehicle = mission.vehicle_config
    pose_source = _open_pose_source(cfg, cfg.mavlink_pose)
    conn = None
    try:
        conn = MavConnection(connection, source_system=cfg.source_system, source_component=cfg.source_component, tlog=setup.tlog_path,
                             signing_key=getattr(setup, "signing_key", None))
        link = AutopilotLink(conn, pose_source if isinstance(pose_source, MavlinkPoseSource) else None)
        wait = heartbeat_timeout if heartbeat_timeout is not None else cfg.connect_timeout_s
        console.print(f"fly: waiting for an autopilot heartbeat on {conn.endpoint} ({wait:g} s)")
        hb = link.wait_heartbeat(wait)
        console.print(f"fly: autopilot system {link.target[0]} component {link.target[1]}, mode {px4.Px4Mode.from_custom_mode(hb.custom_mode)}")
        if isinstance(pose_source, MavlinkPoseSource):
            for msg_id in TELEMETRY_MESSAGES[cfg.mavlink_pose]:
                try:  # not essential: at the autopilot's own rate the pose is older, and the pose timeout watches it
                    res = px4.result_name(link.set_message_rate(msg_id, cfg.telemetry_rate_hz, cfg.ack_timeout_s, cfg.command_retries))
                except LinkError as exc:
                    res = str(exc)
                if res != px4.result_name(px4.MAV_RESULT_ACCEPTED):
                    console.print(f"fly: [yellow]telemetry rate for message {msg_id} not set ({res}); flying at the autopilot's rate[/]")
        hover_override = None
        if vehicle.thrust.hover_throttle == "auto":
            hover_override = link.read_param("MPC_THR_HOVER", cfg.ack_timeout_s * 2, cfg.command_retries)
            if not (vehicle.thrust.min_throttle < hover_override < vehicle.thrust.max_throttle):
                raise LinkError(f"MPC_THR_HOVER = {hover_override:g} lies outside the vehicle's throttle limits")
            console.print(f"fly: hover throttle MPC_THR_HOVER = {hover_override:.3f}")
        shaper = SetpointShaper(vehicle, hover_override, mission.g)
        monitor = FailsafeMonitor(cfg.pose_timeout_s, cfg.heartbeat_timeout_s)
        controller = GameController(setup.schedule)
        session = Session(controller, setup.schedule.horizon, shaper, monitor, cfg, arm=arm, land=cfg.end_action == "land", now=time.monotonic())
        link.attach(session)
        meta = {"mission": mission.name, "connection": connection, "pose": cfg.pose, "rate_hz": cfg.rate_hz, "hover_throttle": shaper.hover_throttle}
        with CsvLogWriter(setup.csv_path, FLY_EXTRA_COLUMNS, meta=meta, flush_every=max(1, int(cfg.rate_hz))) as csv_log:
            with dashboard(link, pose_source) as on_tick:
                result = run_flight(link, pose_source, session, target=link.target, csv_log=csv_log, on_tick=on_tick)
        return result
    finally:
        pose_source.close()
        if conn is not None:
            conn.close()


def fly_command(
    *,
    mission,
    connection: str,
    schedule=None,
    arm: bool = False,
    land: bool = False,
    pose: str | None = None,
    backend: str = "pymavlink",
    log_dir=None,
    rate: float | None = None,
    hold_s: float | None = None,
    heartbeat_timeout: float | None = None,
    no_dashboard: bool = False,
    signing_key=None,
    console,
) -> None:
    """Fly a mission's schedule on an autopilot over MAVLink offboard (see docs/flying.md).

    ``signing_key``: a key file (32 raw bytes or 64 hex characters, docs/safety.md): everything sent is
    signed (MAVLink 2) and unsigned or badly signed input is dropped.
    """
    if backend not in ("pymavlink", "mavsdk"):
        raise InputError(f"--backend must be pymavlink or mavsdk, not {backend!r}")
    key = None
    if signing_key is not None:
        from gameflight.link.connection import load_signing_key

        if backend == "mavsdk":
            raise InputError("--signing-key is supported with --backend pymavlink only")
        key = load_signing_key(signing_key)
    setup = prepare_flight(mission, schedule_path=schedule, pose=pose, rate=rate, hold_s=hold_s, land=land, log_dir=log_dir)
    setup.signing_key = key
    use_dashboard = not no_dashboard and console.is_terminal

    def dashboard(link, pose_source):
        from gameflight.flight.dashboard import Dashboard, PhasePrinter

        if use_dashboard:
            return Dashboard(console, f"gameflight fly {setup.mission.name}", link, pose_source)
        return PhasePrinter(console)

    _sigterm_interrupts()
    console.print(f"fly: {setup.mission.name}, horizon {setup.schedule.horizon:.2f} s at {setup.config.rate_hz:g} Hz, pose {setup.config.pose}, logs in {setup.log_dir}")
    try:
        if backend == "mavsdk":
            from gameflight.flight.mavsdk_backend import fly_mavsdk

            result = fly_mavsdk(setup, connection, arm=arm, heartbeat_timeout=heartbeat_timeout, console=console, dashboard=dashboard)
        else:
            result = _fly_pymavlink(setup, connection, arm=arm, heartbeat_timeout=heartbeat_timeout, dashboard=dashboard, console=console)
    except KeyboardInterrupt:  # during the set-up; the loop handles its own signals
        raise FlightAborted("interrupted during the set-up (nothing was commanded)", action="nothing (the vehicle was not commanded)") from None
    summary = {
        "reason": result.reason.key,
        "detail": result.detail,
        "handover_mode": result.handover_mode,
        "handover_acked": result.handover_acked,
        "signed": key is not None,
        "flown_s": result.duration_s,
        "max_error_m": result.max_error_m,
        "final_error_m": result.final_error_m,
        "hover_throttle": result.hover_throttle,
        "loop": result.loop.summary(),
        "saturation": result.saturation,
        "pose": result.pose_stats,
        "link": result.link_stats,
        "backend": backend,
        "logs": {"tlog": str(setup.tlog_path), "csv": str(setup.csv_path)},
    }
    setup.summary_path.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    _print_summary(console, summary)
    if result.reason.failsafe:
        action = result.handover_mode or "none (the autopilot's own mode stands)"
        if result.handover_mode and result.handover_acked is False:
            action += " (not acknowledged)"
        raise FlightAborted(f"{result.reason.key}: {result.detail}", action=action)


def _sigterm_interrupts() -> None:
    """Until the flight loop takes the signals over, SIGTERM interrupts like Ctrl-C (nothing commanded yet)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return

    def _raise(_signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _raise)


def _print_summary(console, s: dict) -> None:
    from rich.table import Table

    t = Table(title="fly summary", show_header=False)
    t.add_column(style="bold")
    t.add_column()
    t.add_row("end", f"{s['reason']} ({s['detail']})")
    t.add_row("handover", f"{s['handover_mode']} acked={s['handover_acked']}")
    t.add_row("flown", f"{s['flown_s']:.2f} s; position error max {100 * s['max_error_m']:.1f} cm, at the end {100 * s['final_error_m']:.1f} cm")
    loop = s["loop"]
    if "period_err_p99_ms" in loop:
        t.add_row("loop", f"{loop['ticks']} setpoints, period error p99 {loop['period_err_p99_ms']:.3f} ms, {loop['overruns']} overruns")
    if "latency_p99_ms" in loop:
        t.add_row("pose -> setpoint", f"p50 {loop['latency_p50_ms']:.3f} ms, p99 {loop['latency_p99_ms']:.3f} ms")
    sat = s["saturation"]
    t.add_row("saturated", f"{sat['saturated']} of {sat['setpoints']} setpoints")
    t.add_row("pose", f"{s['pose']['received']} received, dropped {s['pose']['dropped']}")
    t.add_row("link", ", ".join(f"{k} {v}" for k, v in s["link"].items()))
    t.add_row("logs", f"{s['logs']['tlog']}, {s['logs']['csv']}")
    console.print(t)
