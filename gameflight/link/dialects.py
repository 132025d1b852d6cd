"""The autopilot dialects gameflight speaks, and the choice of one from a HEARTBEAT.

Each dialect implements :class:`gameflight.link.dialect.AutopilotDialect` in its own
module (PX4: :mod:`gameflight.link.px4`); a new autopilot is a new module and one
line in :data:`DIALECTS`.
"""

from __future__ import annotations

from gameflight.errors import InputError
from gameflight.link.ardupilot import ArduPilotDialect
from gameflight.link.dialect import AutopilotDialect
from gameflight.link.px4 import Px4Dialect

__all__ = ["AUTOPILOT_CHOICES", "DIALECTS", "MAV_AUTOPILOT_NAMES", "autopilot_name", "dialect_for"]


#: the dialects gameflight speaks, by HEARTBEAT ``autopilot`` (MAV_AUTOPILOT)
DIALECTS: dict[int, AutopilotDialect] = {
    Px4Dialect.autopilot_type: Px4Dialect(),
    ArduPilotDialect.autopilot_type: ArduPilotDialect(),
}

#: ``fly --autopilot`` values: "auto" (from the heartbeat) or a dialect forced by name
AUTOPILOT_CHOICES = {"auto": None, "px4": Px4Dialect.autopilot_type, "ardupilot": ArduPilotDialect.autopilot_type}

#: MAV_AUTOPILOT names (common.xml), for messages
MAV_AUTOPILOT_NAMES = {
    0: "MAV_AUTOPILOT_GENERIC",
    1: "MAV_AUTOPILOT_RESERVED",
    2: "MAV_AUTOPILOT_SLUGS",
    3: "MAV_AUTOPILOT_ARDUPILOTMEGA",
    4: "MAV_AUTOPILOT_OPENPILOT",
    5: "MAV_AUTOPILOT_GENERIC_WAYPOINTS_ONLY",
    6: "MAV_AUTOPILOT_GENERIC_WAYPOINTS_AND_SIMPLE_NAVIGATION_ONLY",
    7: "MAV_AUTOPILOT_GENERIC_MISSION_FULL",
    8: "MAV_AUTOPILOT_INVALID",
    9: "MAV_AUTOPILOT_PPZ",
    10: "MAV_AUTOPILOT_UDB",
    11: "MAV_AUTOPILOT_FP",
    12: "MAV_AUTOPILOT_PX4",
    13: "MAV_AUTOPILOT_SMACCMPILOT",
    14: "MAV_AUTOPILOT_AUTOQUAD",
    15: "MAV_AUTOPILOT_ARMAZILA",
    16: "MAV_AUTOPILOT_AEROB",
    17: "MAV_AUTOPILOT_ASLUAV",
    18: "MAV_AUTOPILOT_SMARTAP",
    19: "MAV_AUTOPILOT_AIRRAILS",
    20: "MAV_AUTOPILOT_REFLEX",
}


def autopilot_name(autopilot_type: int) -> str:
    """``MAV_AUTOPILOT_ARDUPILOTMEGA (3)``: the MAV_AUTOPILOT name and number of a heartbeat's autopilot field."""
    n = int(autopilot_type)
    return f"{MAV_AUTOPILOT_NAMES.get(n, 'MAV_AUTOPILOT')} ({n})"


def _choice_of(autopilot_type: int) -> str:
    return next(name for name, t in AUTOPILOT_CHOICES.items() if t == autopilot_type)


def dialect_for(heartbeat, autopilot: str = "auto") -> AutopilotDialect:
    """The dialect of the autopilot whose HEARTBEAT this is (its ``autopilot`` field).

    ``autopilot`` (``fly --autopilot``) forces one by name (:data:`AUTOPILOT_CHOICES`) for a heartbeat
    whose ``autopilot`` is not one of :data:`DIALECTS` (a generic or a relabelled autopilot); "auto"
    reads the heartbeat. A forced dialect that the heartbeat contradicts (``px4`` against a heartbeat
    that says ArduPilot, or the reverse) is refused (:class:`InputError`, naming both): the modes would
    be the wrong autopilot's (PX4's Hold, DO_SET_MODE 4/3, is GUIDED on ArduCopter, where the hover
    thrust then reads as a climb rate: issue 22 item 4).

    Raises :class:`InputError` (exit 2) naming the autopilot type heard when
    gameflight has no dialect for it: nothing may be commanded to an
    autopilot whose modes it does not know (PX4's OFFBOARD request, main mode
    6, is RTL on ArduCopter).
    """
    if autopilot not in AUTOPILOT_CHOICES:
        raise InputError(f"--autopilot must be one of {', '.join(AUTOPILOT_CHOICES)}, not {autopilot!r}")
    forced = AUTOPILOT_CHOICES[autopilot]
    autopilot_type = int(heartbeat.autopilot)
    if forced is not None:
        heard = DIALECTS.get(autopilot_type)
        if heard is not None and autopilot_type != forced:
            raise InputError(
                f"--autopilot {autopilot} ({DIALECTS[forced].name}) contradicts the heartbeat, which says "
                f"{autopilot_name(autopilot_type)} ({heard.name}): fly with --autopilot auto or "
                f"--autopilot {_choice_of(autopilot_type)}; nothing was commanded"
            )
        return DIALECTS[forced]
    dialect = DIALECTS.get(autopilot_type)
    if dialect is None:
        spoken = ", ".join(f"{d.name} = {autopilot_name(t)}" for t, d in DIALECTS.items())
        raise InputError(
            f"the autopilot is {autopilot_name(autopilot_type)}, which gameflight does not speak "
            f"(it speaks {spoken}); nothing was commanded"
        )
    return dialect
