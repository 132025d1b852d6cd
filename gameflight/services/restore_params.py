"""``gameflight restore-params`` as a library call: put back what a killed ``fly`` left changed on a vehicle.

Opens the link as ``fly`` does (pymavlink, the udpin port bound exclusively and locked to the autopilot that
answers), takes the autopilot that answers a parameter read as the vehicle, and restores its record of changed
parameters (:mod:`gameflight.flight.param_record`: each one read, put back when it still reads fly's value,
read back, then out of the record). Nothing else is commanded. Progress goes to ``on_event(level, text)``.

Exit codes: 0 restored or nothing to restore; 2 a bad record file or signing key; 3 no autopilot, or a
parameter that could not be read or put back (it stays in the record).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from gameflight.flight.autopilot import AutopilotLink
from gameflight.flight.param_record import ParamRecord, VehicleIdentity, restore_recorded
from gameflight.link.connection import MavConnection, load_signing_key, parse_url
from gameflight.link.dialects import dialect_for

__all__ = ["RestoreResult", "restore_params"]


@dataclass(frozen=True)
class RestoreResult:
    """What was put back on which vehicle, from which record."""

    vehicle: str  #: the vehicle's identity (system, component, autopilot type)
    record_path: Path
    restored: tuple[tuple[str, float], ...]  #: (name, original value) put back
    had_record: bool  #: whether a record existed at all


def _no_event(level: str, text: str) -> None:
    pass


def restore_params(
    connection: str,
    *,
    heartbeat_timeout_s: float = 10.0,
    record_dir: str | Path | None = None,
    signing_key: str | Path | None = None,
    timeout_s: float = 1.0,
    retries: int = 3,
    source_system: int = 255,
    source_component: int = 191,
    on_event: Callable[[str, str], None] = _no_event,
) -> RestoreResult:
    """Restore the record of changed parameters of the vehicle at ``connection`` (see the module docstring)."""
    key = load_signing_key(signing_key) if signing_key is not None else None
    conn = MavConnection(
        connection,
        source_system=source_system,
        source_component=source_component,
        signing_key=key,
        lock_peer=parse_url(connection).scheme == "udpin",
    )
    try:
        link = AutopilotLink(conn)
        on_event("info", f"waiting for an autopilot heartbeat on {conn.endpoint} ({heartbeat_timeout_s:g} s)")
        hb = link.wait_heartbeat(heartbeat_timeout_s)
        link.target = dialect_for(hb).target_ids(*link.target)  # an autopilot gameflight does not speak: exit 2
        record = ParamRecord.for_vehicle(record_dir, VehicleIdentity.of(link.target, hb))
        had = bool(record.params)
        if not had:
            on_event("info", f"nothing to restore on {record.vehicle}: no record {record.path}")
        restored = restore_recorded(link, record, timeout_s=timeout_s, retries=retries, on_event=on_event)
        return RestoreResult(str(record.vehicle), record.path, tuple(restored), had)
    finally:
        conn.close()
