"""The renderer of the served simulated vehicle (``gameflight sitl MISSION --mavlink URL``); not a command of its own.

:func:`serve_command` calls :func:`gameflight.services.serve.serve_vehicle`
and draws what it reports: a banner, one line per event, a live status line
on a terminal, and the summary.
"""

from __future__ import annotations

from rich.live import Live
from rich.text import Text

from gameflight.services.serve import ServeStart, ServeSummary, serve_vehicle
from gameflight.vehicle_sim.vehicle import SimulatedVehicle

__all__ = ["serve_command", "status_text"]


def status_text(sim: SimulatedVehicle, now: float) -> str:
    """The live status line: time, mode, armed, position (m, ENU), setpoint rate, message counts."""
    p = sim.state.p
    return (
        f"t {now:7.1f} s | {sim.mode_name:<11} {'ARMED' if sim.armed else 'disarmed':<8} | "
        f"p_enu [{p[0]:6.2f} {p[1]:6.2f} {p[2]:6.2f}] m | setpoints {sim.setpoint_rate_hz(now):5.0f} Hz | "
        f"rx {sim.stats.received} tx {sim.stats.sent}"
    )


def banner(start: ServeStart) -> Text:
    return Text.assemble(
        (f"simulated {start.autopilot} vehicle", "bold"),
        f" sys {start.system_id} comp {start.component_id} on ",
        (str(start.url), "cyan"),
        f" (MAVLink 2{', signed' if start.signed else ''}"
        + (f", timestamps kept in {start.signing_state}" if start.signing_state else "")
        + f") | mission {start.mission_name} | "
        f"true hover throttle {start.true_hover_throttle:.3f}"
        + (f" + {start.hover_sag_per_s:g}/s armed" if start.hover_sag_per_s else "")
        + (f", MPC_THR_HOVER {start.reported_hover_throttle:.3f}" if start.reported_hover_throttle is not None else "")
        + f" | telemetry {start.telemetry_rate_hz:g} Hz"
        + (f" | {start.duration_s:g} s" if start.duration_s else " | Ctrl-C to stop"),
    )


def summary_text(summary: ServeSummary) -> str:
    p = summary.final_position_enu
    return (
        f"stopped ({summary.stopped_by}) after {summary.duration_s:.1f} s: {summary.final_mode}, "
        f"{'armed' if summary.armed else 'disarmed'}, p_enu [{p[0]:.2f} {p[1]:.2f} {p[2]:.2f}] m | "
        f"received {summary.received} (dropped undecodable or unsigned {summary.bad}), "
        f"sent {summary.sent}, setpoints {summary.setpoints} "
        f"(rejected {summary.setpoints_rejected}), commands {summary.commands} | "
        f"worst loop lag {summary.max_loop_lag_ms:.1f} ms"
        + (
            f" | signing: {summary.replayed} replayed frames refused"
            + (", timestamps restored" if summary.signing_state_restored else "")
            if summary.signing_state
            else ""
        )
    )


def serve_command(mission, url: str, console, **options) -> ServeSummary:
    """Serve the simulated vehicle and print its banner, events and summary on ``console`` (a Rich console).

    ``mission`` is a path or a loaded mission. Options: ``duration`` (s),
    ``signing_key`` (64 hex digits, a key file or a passphrase),
    ``disturbance`` (a preset name), ``seed``, and any
    :class:`~gameflight.config.vehicle_sim.VehicleSimOptions` field (e.g.
    ``true_hover_throttle``); None values are ignored, unknown names refused.
    """
    live: list[Live] = []

    def on_start(start: ServeStart) -> None:
        console.print(banner(start))
        if getattr(console, "is_terminal", False):
            lv = Live(Text(""), console=console, refresh_per_second=4, transient=True)
            lv.start()
            live.append(lv)

    def on_event(t: float, text: str) -> None:
        console.print(Text.assemble((f"{t:8.2f} s", "dim"), f" {text}"))

    def on_status(sim: SimulatedVehicle, now: float) -> None:
        if live:
            live[0].update(Text(status_text(sim, now)))

    try:
        summary = serve_vehicle(
            mission,
            url,
            on_start=on_start,
            on_event=on_event,
            on_status=on_status if getattr(console, "is_terminal", False) else None,
            **options,
        )
    finally:
        for lv in live:
            lv.stop()
    console.print(summary_text(summary))
    return summary
