"""Serve the simulated vehicle (``gameflight sitl MISSION --mavlink URL``): options checked, key parsed, loop run.

:func:`serve_vehicle` returns a :class:`~gameflight.vehicle_sim.serve.ServeSummary`
and prints nothing: what the CLI shows comes through ``on_start`` (before
the socket opens), ``on_event(t, text)`` and ``on_status(vehicle, now)``.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from pydantic import ValidationError

from gameflight.config.mission import load_mission
from gameflight.config.vehicle_sim import VehicleSimOptions
from gameflight.errors import InputError
from gameflight.link.connection import load_signing_key, parse_url, signing_key_from_passphrase
from gameflight.link.signing_state import default_state_path, load_signing_state
from gameflight.vehicle_sim.dialect import SimDialect
from gameflight.vehicle_sim.px4 import PX4
from gameflight.vehicle_sim.serve import ServeSummary, serve
from gameflight.vehicle_sim.vehicle import SimulatedVehicle

__all__ = ["ServeStart", "ServeSummary", "parse_signing_key", "serve_vehicle"]


@dataclass(frozen=True)
class ServeStart:
    """What is about to be served (told to ``on_start`` before the socket opens)."""

    autopilot: str  #: the dialect's name ("PX4")
    system_id: int
    component_id: int
    url: str
    signed: bool
    mission_name: str
    true_hover_throttle: float  #: normalised thrust that holds hover (at arming)
    telemetry_rate_hz: float
    duration_s: Optional[float]  #: None: until a signal
    #: what MPC_THR_HOVER reports when it is not the true value (a stale parameter), else None
    reported_hover_throttle: Optional[float] = None
    hover_sag_per_s: float = 0.0  #: the true hover throttle's rise per second armed (battery sag)
    signing_state: Optional[str] = None  #: the file keeping the signing timestamps across restarts, or None


#: ``sitl --signing-key env:NAME``: the key (64 hex digits or a passphrase) is the variable NAME's value
KEY_ENV_PREFIX = "env:"


def key_on_command_line(key: str | bytes | None) -> bool:
    """Whether ``key`` is the key itself (hex digits or a passphrase), not a key file nor ``env:NAME``: on a
    command line it is visible to every user of the machine (``ps``, ``/proc/PID/cmdline``)."""
    if key is None or isinstance(key, bytes):
        return False
    text = str(key).strip()
    return not text.startswith(KEY_ENV_PREFIX) and not (os.path.exists(text) or os.path.islink(text))


def parse_signing_key(key: str | bytes | None) -> bytes | None:
    """A key file (the format of ``fly --signing-key``: docs/safety.md), ``env:NAME`` (the variable's value), or
    64 hex digits or a passphrase (SHA-256) given as they are."""
    if key is None or isinstance(key, bytes):
        return key
    text = str(key).strip()
    if text.startswith(KEY_ENV_PREFIX):
        name = text[len(KEY_ENV_PREFIX) :]
        value = os.environ.get(name)
        if not name or value is None or not value.strip():
            raise InputError(f"--signing-key {text}: the environment variable {name!r} is not set (or empty)")
        text = value.strip()
    elif os.path.exists(text) or os.path.islink(text):  # a FIFO or a device is refused there, never taken as text
        return load_signing_key(text)
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return signing_key_from_passphrase(text)


#: the options of ``gameflight sitl --mavlink`` that set a :class:`VehicleSimOptions` field: errors name the option
_OPTION_OF_FIELD = {
    "true_hover_throttle": "--true-hover-throttle",
    "reported_hover_throttle": "--reported-hover-throttle",
    "hover_sag_per_s": "--hover-sag",
}


def _option_name(field: str) -> str:
    """The user-facing name of a simulated-vehicle option (the command-line option where there is one)."""
    return _OPTION_OF_FIELD.get(field, field)


def serve_vehicle(
    mission,
    url: str,
    *,
    duration: float | None = None,
    signing_key: str | bytes | None = None,
    signing_state: str | os.PathLike | None = "default",
    disturbance: str | None = None,
    seed: int | None = None,
    dialect: SimDialect = PX4,
    on_start: Callable[[ServeStart], None] | None = None,
    on_event: Callable[[float, str], None] | None = None,
    on_status: Callable[[SimulatedVehicle, float], None] | None = None,
    **sim_options,
) -> ServeSummary:
    """Serve the simulated vehicle on ``url`` until ``duration`` (s), SIGINT or SIGTERM.

    ``mission`` is a path or a loaded mission; ``signing_key`` 64 hex digits,
    a key file or a passphrase; ``signing_state`` where the signing timestamps are kept across restarts
    ("default": :func:`~gameflight.link.signing_state.default_state_path` of the key; "none" or None: not
    kept, so a restarted vehicle accepts replays of the last minute, as the bare spec does);
    ``disturbance`` a preset name; any other keyword is a :class:`VehicleSimOptions` field
    (e.g. ``true_hover_throttle``), ignored when None. Unknown or invalid options and a bad URL raise
    :class:`InputError` before ``on_start`` is called.
    """
    if isinstance(mission, (str, Path)):
        mission = load_mission(mission)
    key = parse_signing_key(signing_key)
    state_path = None
    if key is not None and signing_state is not None and str(signing_state) != "none":
        state_path = default_state_path(key) if str(signing_state) == "default" else Path(signing_state)
        load_signing_state(state_path)  # a bad state file is refused before anything is shown
    fields = {k: v for k, v in sim_options.items() if v is not None}
    unknown = set(fields) - set(VehicleSimOptions.model_fields)
    if unknown:
        raise InputError(f"unknown simulated-vehicle option(s): {', '.join(sorted(unknown))}")
    parse_url(url)  # a bad URL is refused before anything is shown
    try:
        options = VehicleSimOptions(**fields)
    except ValidationError as exc:
        details = "; ".join(
            f"{_option_name('.'.join(str(x) for x in e['loc']))}: {e['msg']} (got {e.get('input')!r})"
            for e in exc.errors()
        )
        raise InputError(f"bad simulated-vehicle option: {details}") from None
    options = options.with_truth(mission.sitl.vehicle_truth)  # what the simulated vehicle will be
    if on_start is not None:
        on_start(
            ServeStart(
                autopilot=dialect.name,
                system_id=options.system_id,
                component_id=options.component_id,
                url=url,
                signed=key is not None,
                signing_state=str(state_path) if state_path is not None else None,
                mission_name=mission.name,
                true_hover_throttle=float(options.true_hover_throttle or mission.vehicle_config.thrust.hover()),
                telemetry_rate_hz=options.telemetry_rate_hz,
                duration_s=duration,
                reported_hover_throttle=options.reported_hover_throttle,
                hover_sag_per_s=float(options.hover_sag_per_s or 0.0),
            )
        )
    return serve(
        mission,
        url,
        options=options,
        dialect=dialect,
        duration=duration,
        signing_key=key,
        signing_state=state_path,
        disturbance=disturbance,
        seed=seed,
        on_event=on_event,
        on_status=on_status,
    )
