"""The flight watches the vehicle (issue 11 items 1, 2): a disarm or a mode nobody asked for, ACKs addressed to
someone else, ACKs for commands fly never sent, a Hold nobody acknowledged, a loop that stalled.

Lockstep flights (tests/support/lockstep.py): the flyer and the simulated PX4 in one process on a simulated
clock over real loopback UDP; frames of a second ground station (system 254) are injected on the link.
"""

from __future__ import annotations

import pytest

from conftest import ROOT
from gameflight.config.fly import FlyConfig
from gameflight.config.mission import load_mission
from gameflight.flight.failsafe import EndReason
from gameflight.link import px4
from gameflight.link.connection import mavlink_module
from gameflight.planner import plan
from gameflight.services.fly import flight_config
from support.lockstep import DOWN, UP, Lockstep, short_mission

pytestmark = pytest.mark.slow

MISSION = ROOT / "missions" / "viviani.yaml"
HOLD_MODE = (int(px4.HOLD.main), int(px4.HOLD.sub))
GCS = (254, 190)  #: a second ground station
FLYER = (255, 191)  #: fly's ids (fly.source_system, fly.source_component)


@pytest.fixture(scope="module")
def viviani():
    mission = load_mission(MISSION)
    return mission, plan(mission)


#: the flights whose point is at the end of the schedule (the Hold, the parameter put back) or that must simply not
#: end early fly this much of the Viviani curve from its start, in the air, instead of the whole 16 s from the ground
SHORT_HORIZON_S = 4.0


@pytest.fixture(scope="module")
def short_viviani():
    mission = short_mission(load_mission(MISSION), SHORT_HORIZON_S)
    return mission, plan(mission)


def _config(mission, **overrides) -> FlyConfig:
    cfg = flight_config(mission, hold_s=overrides.pop("hold_s", 0.5))
    return FlyConfig.model_validate({**cfg.model_dump(), **overrides})


def _fly(mission, schedule, cfg, **kwargs):
    with Lockstep(mission, schedule, cfg, **kwargs) as ls:
        return ls.fly(arm=True)


def _mav(src):
    return mavlink_module().mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])


class AtOffboard:
    """``on_step``: at ``dt`` simulated seconds after the vehicle entered OFFBOARD, call ``action(ls, t)`` once
    (each of several (dt, action) pairs)."""

    def __init__(self, *steps):
        self.steps = sorted(steps, key=lambda s: s[0])
        self.done: list[float] = []

    def __call__(self, ls, t):
        t_on = ls.offboard_since()
        while t_on is not None and len(self.done) < len(self.steps) and t >= t_on + self.steps[len(self.done)][0]:
            self.steps[len(self.done)][1](ls, t)
            self.done.append(t)


def _gcs_arm_disarm(arm: bool):
    gcs = _mav(GCS)
    p2 = 0.0 if arm else float(px4.ARM_DISARM_FORCE_MAGIC)
    msg = gcs.command_long_encode(1, 1, px4.MAV_CMD_COMPONENT_ARM_DISARM, 0, float(arm), p2, 0, 0, 0, 0, 0)
    return lambda ls, t: ls.relay.inject(UP, bytes(msg.pack(gcs)))


def _setpoints_after(run, t: float) -> int:
    return sum(1 for tt, m in run.vehicle_inbox if m.get_type() == "SET_ATTITUDE_TARGET" and tt > t)


def test_a_disarm_by_another_ground_station_ends_the_flight_and_a_rearm_never_restarts_it(viviani):
    """A second ground station force-disarms 3 s into offboard and re-arms 1 s later: fly ends at the first
    heartbeat that says disarmed (exit 4, 'disarmed', nothing asked), and no setpoint follows, re-armed or not.
    The distance limit and the divergence rule are off here: they would end the falling vehicle's flight first
    ('too far' or 'diverged', in Hold), and the point is the heartbeat (PX4 sends it at 1 Hz). Before: fly streamed
    to the end and called it 'completed'."""
    from gameflight.config.fly import DivergenceConfig

    mission, schedule = viviani
    steps = AtOffboard((3.0, _gcs_arm_disarm(False)), (4.0, _gcs_arm_disarm(True)))
    cfg = _config(mission, max_position_error_m=None, divergence=DivergenceConfig(enabled=False))
    run = _fly(mission, schedule, cfg, on_step=steps)
    r = run.result
    assert r.reason is EndReason.DISARMED and r.reason.failsafe and r.handover_mode is None, r
    t_disarm = steps.done[0]
    assert 3.0 <= r.duration_s <= 3.0 + 1.0 + 0.02, r  # the next 1 Hz heartbeat
    assert _setpoints_after(run, t_disarm + 1.0 + 0.02) == 0
    assert any("disarmed" in text for _, text in run.vehicle_events)


def test_a_stray_accepted_arm_ack_for_someone_else_does_not_arm_fly(viviani):
    """The vehicle never hears fly's ARM; an ACCEPTED ACK for ARM addressed to another ground station arrives
    every 20 ms. fly must not take it for its own: no ACK of its own, 'arm refused', nothing else asked.
    Before: fly believed it armed and went on to ask OFFBOARD of a disarmed vehicle."""
    mission, schedule = viviani
    vehicle = _mav((1, 1))
    ack = vehicle.command_ack_encode(px4.MAV_CMD_COMPONENT_ARM_DISARM, px4.MAV_RESULT_ACCEPTED, 0, 0, *GCS)
    data = bytes(ack.pack(vehicle))

    def stray(ls, t):
        ls.relay.inject(DOWN, data)

    def deaf_to_arm(msg):
        return not (msg.get_type() == "COMMAND_LONG" and msg.command == px4.MAV_CMD_COMPONENT_ARM_DISARM)

    run = _fly(mission, schedule, _config(mission), on_step=stray, vehicle_filter=deaf_to_arm)
    r = run.result
    assert r.reason is EndReason.ARM_REFUSED and "no ACK" in r.detail, r
    assert not run.commands(px4.MAV_CMD_DO_SET_MODE), "fly asked a mode of a vehicle it never armed"
    assert r.link_stats["foreign_acks"] > 10, r.link_stats


def test_an_ack_addressed_to_fly_for_a_command_it_never_sent_stops_the_flight(viviani):
    """2 s into offboard an ACK addressed to fly's ids arrives for a takeoff fly never sent: someone commands the
    vehicle as fly. fly stops in Hold, 'another controller'. Before: ignored, the flight completed."""
    mission, schedule = viviani
    vehicle = _mav((1, 1))
    ack = vehicle.command_ack_encode(px4.MAV_CMD_NAV_TAKEOFF, px4.MAV_RESULT_ACCEPTED, 0, 0, *FLYER)
    steps = AtOffboard((2.0, lambda ls, t: ls.relay.inject(DOWN, bytes(ack.pack(vehicle)))))
    run = _fly(mission, schedule, _config(mission), on_step=steps)
    r = run.result
    assert r.reason is EndReason.ANOTHER_CONTROLLER and r.handover_mode == "AUTO.LOITER" and r.handover_acked, r
    assert 2.0 <= r.duration_s <= 2.01, r


def test_a_hold_nobody_acknowledges_at_the_end_is_not_a_completed_flight(short_viviani):
    """The schedule is flown but the vehicle never hears the Hold: after fly.command_retries tries the flight ends
    'hand-over not acknowledged' (a failsafe: exit 4), not 'completed' (exit 0). Before: 'completed'."""
    mission, schedule = short_viviani

    def deaf_to_hold(msg):
        return not (
            msg.get_type() == "COMMAND_LONG"
            and msg.command == px4.MAV_CMD_DO_SET_MODE
            and (int(msg.param2), int(msg.param3)) == HOLD_MODE
        )

    cfg = _config(mission)
    run = _fly(mission, schedule, cfg, vehicle_filter=deaf_to_hold)
    r = run.result
    assert r.reason is EndReason.HANDOVER_UNACKED and r.reason.failsafe and r.handover_acked is False, r
    assert len(run.commands(px4.MAV_CMD_DO_SET_MODE, HOLD_MODE)) == cfg.command_retries
    assert r.duration_s >= schedule.horizon, r


def test_a_hold_denied_at_the_end_is_not_a_completed_flight(short_viviani):
    """The vehicle never hears the Hold, and a DENIED ACK for DO_SET_MODE addressed to fly arrives every 20 ms from
    just before the end: the Hold is answered DENIED: 'hand-over not acknowledged' (exit 4), the detail says so."""
    mission, schedule = short_viviani

    def deaf_to_hold(msg):
        return not (
            msg.get_type() == "COMMAND_LONG"
            and msg.command == px4.MAV_CMD_DO_SET_MODE
            and (int(msg.param2), int(msg.param3)) == HOLD_MODE
        )

    vehicle = _mav((1, 1))
    denied = bytes(
        vehicle.command_ack_encode(px4.MAV_CMD_DO_SET_MODE, px4.MAV_RESULT_DENIED, 0, 0, *FLYER).pack(vehicle)
    )

    def deny(ls, t):
        t_on = ls.offboard_since()
        if t_on is not None and t >= t_on + schedule.horizon + 0.5 - 0.1:
            ls.relay.inject(DOWN, denied)

    run = _fly(mission, schedule, _config(mission), vehicle_filter=deaf_to_hold, on_step=deny)
    r = run.result
    assert r.reason is EndReason.HANDOVER_UNACKED and r.handover_acked is False and "DENIED" in r.detail, r


def _stall(seconds: float):
    """The flyer stops (SIGSTOP) for ``seconds`` while the vehicle runs on: its telemetry piles up unread in fly's
    socket, as after a SIGCONT."""

    def action(ls, t):
        on_step, ls.on_step = ls.on_step, None
        try:
            ls.run_vehicle_until(t + seconds)
        finally:
            ls.on_step = on_step

    return action


def test_a_stalled_loop_holds_instead_of_steering_from_old_data(short_viviani):
    """The flyer stalls 0.3 s, 3 s into offboard (the vehicle keeps the last setpoint; its own offboard-loss time is
    1 s): the first period after it is 0.3 s late, past fly.max_stall_s = 0.1 s: Hold, 'stalled', exit 4.
    Before: the poses read after the stall looked fresh and fly steered on."""
    mission, schedule = short_viviani
    steps = AtOffboard((3.0, _stall(0.3)))
    run = _fly(mission, schedule, _config(mission), on_step=steps)
    r = run.result
    assert r.reason is EndReason.STALLED and r.handover_mode == "AUTO.LOITER" and r.handover_acked, r
    assert "ms late" in r.detail and 3.0 <= r.duration_s <= 3.0 + 0.3 + 0.02, r


def test_max_stall_s_null_turns_the_stall_check_off(short_viviani):
    """The control of the test above (the same flight): with fly.max_stall_s null the same stall is flown through."""
    mission, schedule = short_viviani
    run = _fly(mission, schedule, _config(mission, max_stall_s=None), on_step=AtOffboard((3.0, _stall(0.3))))
    assert run.result.reason is not EndReason.STALLED, run.result


def test_the_offboard_loss_time_is_short_for_the_flight_and_restored_after(short_viviani):
    """fly.offboard_loss_s = 0.5: COM_OF_LOSS_T is set to 0.5 s before the switch (read back) and put back to the
    vehicle's 1 s after the Hold (0.5 is the default); null leaves it alone. Before: COM_OF_LOSS_T stayed at 1 s."""
    mission, schedule = short_viviani
    run = _fly(mission, schedule, _config(mission, offboard_loss_s=0.5))
    assert run.result.reason is EndReason.COMPLETED, run.result
    params = [(t, text) for t, text in run.vehicle_events if text.startswith("param COM_OF_LOSS_T")]
    assert [text for _, text in params] == ["param COM_OF_LOSS_T = 0.5", "param COM_OF_LOSS_T = 1"], params
    t_on = min(t for t, text in run.vehicle_events if "-> OFFBOARD" in text)
    hold = run.commands(px4.MAV_CMD_DO_SET_MODE, HOLD_MODE)
    assert params[0][0] < t_on and params[1][0] >= hold[0][0], (params, t_on)
    assert any("COM_OF_LOSS_T set to 0.5 s" in text for _, text in run.events)
    assert _config(mission).offboard_loss_s == 0.5  # the default
    left = _fly(mission, schedule, _config(mission, offboard_loss_s=None))
    assert not any(text.startswith("param COM_OF_LOSS_T") for _, text in left.vehicle_events)


class _FakeHeartbeatFirst(Lockstep):
    """A lockstep flight whose flyer hears an unsigned PX4 HEARTBEAT from system 42 before the vehicle's first."""

    def _vehicle_step(self) -> None:
        if not getattr(self, "_faked", False):
            self._faked = True
            fake = _mav((42, 1))
            armed = px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            hb = fake.heartbeat_encode(
                px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4, armed, px4.POSCTL.custom_mode, px4.MAV_STATE_STANDBY, 3
            )
            self.relay.inject(DOWN, bytes(hb.pack(fake)))
        super()._vehicle_step()


def test_a_fake_heartbeat_heard_first_does_not_choose_the_target(short_viviani):
    """A HEARTBEAT from system 42 (nobody behind it) arrives before the vehicle's: fly asks 42 for a parameter,
    hears nothing, passes it over and targets the vehicle (system 1), which answers; the flight completes.
    Before: fly targeted system 42 and never heard its vehicle."""
    mission, schedule = short_viviani
    with _FakeHeartbeatFirst(mission, schedule, _config(mission)) as ls:
        run = ls.fly(arm=True)
    assert run.error is None and run.result is not None, run.error
    assert any("autopilot system 1 component 1" in text for _, text in run.events), run.events
    assert run.result.reason is EndReason.COMPLETED, run.result
