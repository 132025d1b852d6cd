"""Arming judged by the heartbeat as well as by its ACK, and what fly armed disarmed when it gives up on the
ground (issue 22, item 10).

Before: against a vehicle whose COMMAND_ACKs did not reach fly (lost, or sent without target ids as older
firmware does), the vehicle armed (its heartbeats said so) while fly counted "no ACK to the arm command after 3
tries", ended "arm refused", exit 4, and left the vehicle armed on the ground with nothing streaming. Now the
heartbeat's armed flag counts, and a flight that ends before its switch disarms (not forced) what fly armed.

The flyer's real assembly against the simulated vehicle on a simulated clock (tests/support/lockstep.py).
"""

from __future__ import annotations

import pytest

from gameflight.flight.failsafe import EndReason
from gameflight.link import px4
from support.lockstep import LinkFaults, Lockstep, short_hold_config

pytestmark = pytest.mark.slow

COMMAND_ACK = 77
ARM = px4.MAV_CMD_COMPONENT_ARM_DISARM


def _arms(inbox) -> list:
    return [m for _, m in inbox if m.get_type() == "COMMAND_LONG" and m.command == ARM]


def test_an_arm_whose_acks_are_lost_is_seen_armed_in_the_heartbeat_and_flown(viviani):
    mission, schedule = viviani
    box = {}

    def cut(direction, msg_id, t_s):  # every COMMAND_ACK lost from the ARM until the first mode request
        if direction != "down" or msg_id != COMMAND_ACK or "ls" not in box:
            return False
        inbox = box["ls"].inbox
        armed = any(m.get_type() == "COMMAND_LONG" and m.command == ARM for _, m in inbox)
        switched = any(m.get_type() == "COMMAND_LONG" and m.command == px4.MAV_CMD_DO_SET_MODE for _, m in inbox)
        return direction == "down" and msg_id == COMMAND_ACK and armed and not switched

    with Lockstep(mission, schedule, short_hold_config(mission), faults=LinkFaults(cut=cut)) as ls:
        box["ls"] = ls
        run = ls.fly(arm=True)
        lost = run.relay["down"]["cut"]
    assert run.error is None, run.error
    assert lost >= 1  # the ARM's ACK never reached fly
    r = run.result
    print(f"\nACKs lost {lost}; arms sent {len(_arms(run.vehicle_inbox))}; {r.reason.key}: {r.detail}")
    assert r.reason is EndReason.COMPLETED, r  # before: "arm refused", exit 4, the vehicle armed on the ground


def test_an_armed_vehicle_that_refuses_the_switch_is_disarmed_on_the_ground(viviani):
    mission, schedule = viviani

    def deaf_to_offboard(m) -> bool:  # the vehicle never hears the OFFBOARD request (nor answers it)
        is_switch = m.get_type() == "COMMAND_LONG" and m.command == px4.MAV_CMD_DO_SET_MODE
        return not (is_switch and int(m.param2) == px4.MainMode.OFFBOARD)

    with Lockstep(mission, schedule, short_hold_config(mission), vehicle_filter=deaf_to_offboard) as ls:
        run = ls.fly(arm=True)
        armed = ls.sim.armed
    r = run.result
    print(f"\n{r.reason.key}: {r.detail}; hand-over {r.handover_mode} acked {r.handover_acked}; armed after {armed}")
    assert r.reason is EndReason.OFFBOARD_REFUSED and r.handover_mode == "disarm" and r.handover_acked is True, r
    arms = _arms(run.vehicle_inbox)
    assert [m.param1 for m in arms][0] == 1.0 and arms[-1].param1 == 0.0 and arms[-1].param2 == 0.0  # not forced
    assert not armed  # before: Hold asked, the vehicle left armed on the ground
