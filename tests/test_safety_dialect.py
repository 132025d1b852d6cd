"""A forced dialect that the vehicle's heartbeat contradicts is refused before anything is commanded (issue 22, item 4).

Before: ``fly --autopilot px4`` against an ArduCopter (``fly.offboard_loss_s: null``) had its OFFBOARD
request DENIED, then asked PX4's Hold (DO_SET_MODE 4/3), which ArduCopter reads as GUIDED, and kept
streaming hover thrust 0.35, which GUIDED without GUID_OPTIONS bit 3 reads as a climb rate: the vehicle
sank from 1.0 m to 0.28 m while fly reported "commanded to AUTO.LOITER". Now :func:`dialect_for` refuses
the contradiction (exit 2), naming both the forced dialect and the heartbeat's autopilot.

The flyer's real assembly against the simulated vehicle on a simulated clock (tests/support/lockstep.py).
"""

from __future__ import annotations

import pytest

from gameflight.errors import InputError
from gameflight.vehicle_sim.ardupilot import ArduCopterSimDialect
from support.lockstep import Lockstep, short_hold_config

pytestmark = pytest.mark.slow


def _sent_to_vehicle(run) -> set[str]:
    """Message types the vehicle received that command or change it (not the read-only requests)."""
    kinds = {m.get_type() for _, m in run.vehicle_inbox}
    return kinds & {"COMMAND_LONG", "COMMAND_INT", "PARAM_SET", "SET_MODE", "SET_ATTITUDE_TARGET"}


@pytest.mark.parametrize(
    ("forced", "vehicle", "heard"),
    [
        ("px4", "ardupilot", "MAV_AUTOPILOT_ARDUPILOTMEGA (3) (ArduPilot)"),
        ("ardupilot", "px4", "MAV_AUTOPILOT_PX4 (12) (PX4)"),
    ],
)
def test_a_forced_dialect_the_heartbeat_contradicts_is_refused_before_anything_is_commanded(
    viviani, forced, vehicle, heard
):
    mission, schedule = viviani
    dialect = ArduCopterSimDialect(guid_options=8) if vehicle == "ardupilot" else None
    with Lockstep(mission, schedule, short_hold_config(mission, offboard_loss_s=None), dialect=dialect) as ls:
        run = ls.fly(arm=True, autopilot=forced)
        armed, modes = ls.sim.armed, [text for _, text in ls.sim.events if text.startswith("mode ")]
    assert run.result is None and isinstance(run.error, InputError), (run.error, run.result)
    assert run.error.exit_code == 2
    text = str(run.error)
    print(f"\n{text}")
    forced_name = {"px4": "PX4", "ardupilot": "ArduPilot"}[forced]
    assert f"--autopilot {forced} ({forced_name}) contradicts the heartbeat, which says {heard}" in text
    assert "nothing was commanded" in text
    assert not _sent_to_vehicle(run), _sent_to_vehicle(run)  # no arm, no mode, no parameter, no setpoint
    assert not armed and not modes, modes  # the vehicle never left its boot mode


def test_a_forced_dialect_still_names_a_heartbeat_it_does_not_contradict(viviani):
    """The forced dialect agrees with the heartbeat: flown as with ``auto`` (the set-up goes on to arm)."""
    mission, schedule = viviani
    with Lockstep(mission, schedule, short_hold_config(mission)) as ls:
        run = ls.fly(arm=True, autopilot="px4")
    assert run.error is None, run.error
    assert run.result.reason.key == "completed", run.result
