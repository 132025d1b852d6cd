"""``gameflight sitl``: the declaration of the command, one call into the library, its renderer.

With ``--mavlink`` the simulated vehicle is served in real time instead (the one branch on it).
"""

from __future__ import annotations

from contextlib import nullcontext
from pathlib import Path
from typing import Optional

import typer

from gameflight.cli.console import console, notice_engine_compile


def sitl(
    mission: Path = typer.Argument(..., help="Mission YAML file."),
    controller: str = typer.Option(
        "game", "--controller", help="game (eq. 23), geometric (Lee 2010) or cascade (PX4-style)."
    ),
    disturbance: Optional[str] = typer.Option(
        None,
        "--disturbance",
        help=(
            "Override the mission's disturbance: none, drag, rate_bias, paper (drag + 10 % rate bias), "
            "wind, thrust_bias."
        ),
    ),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout instead of a table."),
    log: Optional[Path] = typer.Option(None, "--log", help="Write the flight to this CSV log (docs/flight-log.md)."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Draw the 3D path and the errors to this PNG file."),
    seed: Optional[int] = typer.Option(
        None, "--seed", help="Seed of gusts and sensor noise (default: sitl.seed of the mission)."
    ),
    alpha: Optional[float] = typer.Option(None, "--alpha", help="Override the mission's alpha (control penalty)."),
    beta: Optional[float] = typer.Option(
        None, "--beta", help="Override the mission's beta (disturbance penalty; inf allowed)."
    ),
    window: Optional[tuple[float, float]] = typer.Option(
        None,
        "--window",
        help="Score window START END in s (default: sitl.metrics.window_s, 6 s to 2 s before the end).",
    ),
    duration: Optional[float] = typer.Option(
        None, "--duration", help="Flight length in s (default: the schedule's horizon)."
    ),
    schedule: Optional[Path] = typer.Option(
        None, "--schedule", help="Fly this planned schedule (.npz) instead of planning the mission now."
    ),
    force_schedule: bool = typer.Option(
        False,
        "--force-schedule",
        help="Fly a --schedule not planned for this mission (hash, vehicle, horizon, rate, reference box); "
        "the vehicle's limits are still checked (docs/safety.md).",
    ),
    integral: Optional[bool] = typer.Option(
        None,
        "--integral/--no-integral",
        help="Game integral action on (the mission's game.integral, or its defaults) or off (default: the mission's); "
        "on needs the rate-lag model (--rate-lag-aware): the integral alone is refused.",
    ),
    rate_lag_aware: Optional[bool] = typer.Option(
        None,
        "--rate-lag-aware/--no-rate-lag-aware",
        help="Game model of the rate-loop lag (vehicle file's rate_loop) on or off (default: the mission's).",
    ),
    mavlink: Optional[str] = typer.Option(
        None,
        "--mavlink",
        help="Serve the simulated vehicle as a PX4-like autopilot on this MAVLink URL instead (for `gameflight fly`).",
    ),
    autopilot: str = typer.Option(
        "px4",
        "--autopilot",
        help="With --mavlink: the simulated autopilot, px4 or ardupilot (ArduCopter; docs/ardupilot.md).",
    ),
    hover_throttle: Optional[float] = typer.Option(
        None,
        "--true-hover-throttle",
        "--hover-throttle",
        help="The simulated vehicle's TRUE hover throttle (default: sitl.vehicle_truth, else the vehicle file's), "
        "to test a thrust-model mismatch.",
    ),
    reported_hover_throttle: Optional[float] = typer.Option(
        None,
        "--reported-hover-throttle",
        help="What the hover parameter (MPC_THR_HOVER) reports, a stale value (default: sitl.vehicle_truth, else the "
        "true one); used where the vehicle file says hover_throttle: auto.",
    ),
    hover_sag: Optional[float] = typer.Option(
        None,
        "--hover-sag",
        help="Battery sag: the true hover throttle rises this much per second (after the start; with --mavlink "
        "after arming). Default: sitl.vehicle_truth, else 0.",
    ),
    hover_estimator: Optional[bool] = typer.Option(
        None,
        "--hover-estimator/--no-hover-estimator",
        help="Without --mavlink: fly the hover-throttle estimator (fly.hover_estimator) or not (default: "
        "sitl.hover_estimator; unset: when the vehicle differs from its file, as fly would).",
    ),
    disturbance_observer: Optional[bool] = typer.Option(
        None,
        "--disturbance-observer/--no-disturbance-observer",
        help="Without --mavlink: fly the game with the disturbance observer (fly.disturbance_observer) or not "
        "(default: sitl.disturbance_observer; unset: when the vehicle is not the model, as fly would).",
    ),
    signing_key: Optional[str] = typer.Option(
        None,
        "--signing-key",
        help="With --mavlink: MAVLink 2 signing key: a key file (as fly's), env:NAME (the key in the environment "
        "variable NAME), or 64 hex digits or a passphrase (visible to other users in ps: a warning); unsigned input "
        "is then dropped.",
    ),
    signing_state: str = typer.Option(
        "default",
        "--signing-state",
        show_default=False,
        help="With --mavlink --signing-key: the file keeping the signing timestamps across restarts, so that a "
        "restarted vehicle refuses replayed frames (default: ~/.local/state/gameflight/signing-FINGERPRINT.json; "
        "'none': not kept).",
    ),
    entry: str = typer.Option(
        "none",
        "--entry",
        help="Without --mavlink: none (default: the paper's step start from the initial state) or plan (the entry "
        "fly plans: take-off or join to the reference's start, flown with the mission as one schedule).",
    ),
    initial_position: Optional[tuple[float, float, float]] = typer.Option(
        None,
        "--initial-position",
        help="Start the vehicle here at rest, level (X Y Z in m, world z up; Z = 0: on the ground) instead of "
        "sitl.initial_state.",
    ),
    rate_lag: Optional[float] = typer.Option(
        None, "--rate-lag", help="The plant's body-rate lag, s (sitl.plant.rate_time_constant_s)."
    ),
    from_campaign: Optional[Path] = typer.Option(
        None,
        "--from-campaign",
        help="Fly one flight of this campaign file (with --flight N; --controller takes the campaign's names: "
        "game, game_hover, game_integral, game_lag, game_all, geometric, cascade) and print its row.",
    ),
    flight: Optional[int] = typer.Option(None, "--flight", help="With --from-campaign: the flight (world) index."),
) -> None:
    """Fly the mission in the built-in plant (eq. 1, RK4 at 1 kHz) faster than real time and print the scores."""
    if from_campaign is not None or flight is not None:
        _campaign_flight(
            mission,
            from_campaign,
            flight,
            controller,
            log,
            plot,
            json_out,
            {
                "--disturbance": disturbance,
                "--seed": seed,
                "--alpha": alpha,
                "--beta": beta,
                "--window": window,
                "--duration": duration,
                "--schedule": schedule,
                "--integral/--no-integral": integral,
                "--rate-lag-aware/--no-rate-lag-aware": rate_lag_aware,
                "--mavlink": mavlink,
                "--true-hover-throttle": hover_throttle,
                "--reported-hover-throttle": reported_hover_throttle,
                "--hover-sag": hover_sag,
                "--hover-estimator/--no-hover-estimator": hover_estimator,
                "--signing-key": signing_key,
                "--signing-state": None if signing_state == "default" else signing_state,
                "--entry": None if entry == "none" else entry,
                "--initial-position": initial_position,
                "--rate-lag": rate_lag,
            },
        )
        return
    if mavlink is not None:  # real time behind MAVLink 2 until --duration, Ctrl-C or SIGTERM
        from gameflight.cli.serve import serve_command
        from gameflight.config.mission import load_mission
        from gameflight.errors import InputError
        from gameflight.vehicle_sim.ardupilot import sim_dialect

        if hover_estimator is not None:
            raise InputError(
                "--hover-estimator/--no-hover-estimator: with --mavlink the estimator is the flyer's "
                "(fly.hover_estimator of the mission gameflight fly flies)"
            )
        if entry != "none":
            raise InputError("--entry: with --mavlink the entry is the flyer's (gameflight fly --entry)")
        if disturbance_observer is not None:
            raise InputError(
                "--disturbance-observer/--no-disturbance-observer: with --mavlink the observer is the flyer's "
                "(fly.disturbance_observer of the mission gameflight fly flies)"
            )

        from gameflight.services.serve import key_on_command_line

        if key_on_command_line(signing_key):
            console(stderr=True).print(
                "warning: --signing-key holds the key itself, which every user of this machine can read in ps "
                "(/proc/PID/cmdline); give a key file or env:NAME instead (docs/safety.md)"
            )
        serve_command(
            mission=load_mission(mission).with_sitl_start(initial_position, rate_lag),
            url=mavlink,
            console=console(),
            disturbance=disturbance,
            seed=seed,
            duration=duration,
            true_hover_throttle=hover_throttle,
            reported_hover_throttle=reported_hover_throttle,
            hover_sag_per_s=hover_sag,
            signing_key=signing_key,
            signing_state=signing_state,
            dialect=sim_dialect(autopilot),
        )
        return
    from gameflight.cli.render import render_sitl, sitl_progress
    from gameflight.services.sitl import fly_sitl

    out = console()
    notice_engine_compile()
    with nullcontext(None) if json_out else sitl_progress(out, f"{mission.stem} ({controller})") as on_progress:
        outcome = fly_sitl(
            mission,
            controller=controller,
            disturbance=disturbance,
            log=log,
            plot=plot,
            seed=seed,
            alpha=alpha,
            beta=beta,
            window=window,
            duration=duration,
            schedule=schedule,
            force_schedule=force_schedule,
            integral=integral,
            rate_lag_aware=rate_lag_aware,
            on_progress=on_progress,
            true_hover_throttle=hover_throttle,
            reported_hover_throttle=reported_hover_throttle,
            hover_sag_per_s=hover_sag,
            hover_estimator=hover_estimator,
            entry=entry,
            initial_position=initial_position,
            rate_lag=rate_lag,
            disturbance_observer=disturbance_observer,
        )
    render_sitl(outcome, out, json_out=json_out)


def _campaign_flight(mission, from_campaign, flight, controller, log, plot, json_out, others: dict) -> None:
    """``--from-campaign FILE --flight N``: one campaign flight alone, its row printed (the campaign's options only)."""
    from gameflight.cli.render import render_campaign_flight
    from gameflight.errors import InputError
    from gameflight.services.campaign import reproduce_flight

    if from_campaign is None or flight is None:
        raise InputError("--from-campaign FILE and --flight N go together")
    given = [name for name, value in others.items() if value is not None]
    if given:
        raise InputError(f"--from-campaign flies the campaign's world as drawn: {', '.join(given)} cannot change it")
    outcome = reproduce_flight(from_campaign, mission, flight=flight, controller=controller, log=log, plot=plot)
    render_campaign_flight(outcome, console(), json_out=json_out)
