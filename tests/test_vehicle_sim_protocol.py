"""The simulated PX4 vehicle's protocol state machine, fed pymavlink messages on a simulated clock.

No sockets here (tests/test_vehicle_sim_wire.py and _mavsdk.py run the real
process); numbers are pinned to closed forms: constant-acceleration climbs,
constant-rate rotations, PX4's own mode encoding as pymavlink decodes it.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from gameflight import frames
from gameflight.config.mission import load_mission
from gameflight.config.vehicle_sim import VehicleSimOptions
from gameflight.core.quat import quat_to_rot
from gameflight.link import px4
from gameflight.link.connection import mavlink_module
from gameflight.vehicle_sim.vehicle import build_vehicle_sim

G = 9.80665
MISSION = "missions/viviani.yaml"  # quad_690g: hover throttle 0.35, starts on the ground facing east (NED yaw 90 deg)


@pytest.fixture(scope="module")
def mavutil():
    return mavlink_module()


@pytest.fixture(scope="module")
def mission():
    return load_mission(MISSION)


class Harness:
    """A vehicle on a simulated clock and a peer (sys 255, comp 191) that encodes messages to it."""

    def __init__(self, mavutil, mission, **options):
        ml = mavutil.mavlink
        self.ml = ml
        self.sim = build_vehicle_sim(
            mission, VehicleSimOptions(**options), ml.MAVLink(None, srcSystem=1, srcComponent=1)
        )
        self.peer = ml.MAVLink(None, srcSystem=255, srcComponent=191)
        self.t = 0.0
        self.out: list = []

    def _deliver(self, msg):
        # as on the wire: pack (sets the source ids and the sequence), then decode
        buf = msg.pack(self.peer)
        decoded = self.peer.decode(bytearray(buf))
        return self.sim.handle(decoded, self.t)

    def command(self, cmd, *params, target=(1, 1)):
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        return self._deliver(self.peer.command_long_encode(target[0], target[1], cmd, 0, *p))

    def ack(self, cmd, *params, target=(1, 1)):
        replies = self.command(cmd, *params, target=target)
        acks = [m for m in replies if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].command == cmd
        return acks[0].result

    def setpoint(
        self,
        thrust,
        rates_frd=(0.0, 0.0, 0.0),
        mask=px4.TYPE_MASK_BODY_RATES_THRUST,
        q=(0.0, 0.0, 0.0, 0.0),
        target=(1, 1),
    ):
        return self._deliver(
            self.peer.set_attitude_target_encode(0, target[0], target[1], mask, list(q), *rates_frd, thrust)
        )

    def run(
        self,
        duration,
        *,
        thrust=None,
        rates_frd=(0.0, 0.0, 0.0),
        mask=px4.TYPE_MASK_BODY_RATES_THRUST,
        rate_hz=50.0,
        dt=0.001,
    ):
        """Advance the clock, streaming a setpoint at rate_hz when thrust is given; collect telemetry."""
        end = self.t + duration
        next_sp = self.t
        while self.t < end - 1e-12:
            if thrust is not None and self.t >= next_sp - 1e-12:
                self.setpoint(thrust, rates_frd, mask)
                next_sp += 1.0 / rate_hz
            self.out.extend(self.sim.update(self.t))
            self.t = round(self.t + dt, 9)
        self.out.extend(self.sim.update(self.t))

    def take_off_in_offboard(self, thrust=0.5):
        """Stream, switch to OFFBOARD, arm, and send one setpoint at once so the thrust acts from now."""
        self.run(0.3, thrust=thrust)
        assert self.ack(px4.MAV_CMD_DO_SET_MODE, 1, px4.MainMode.OFFBOARD, 0) == px4.MAV_RESULT_ACCEPTED
        assert self.ack(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1) == px4.MAV_RESULT_ACCEPTED
        self.setpoint(thrust)

    def heartbeat(self):
        return self.sim.build_message(px4.MSG_ID_HEARTBEAT, self.t)

    def q_ned_frd(self):
        m = self.sim.build_message(px4.MSG_ID_ATTITUDE_QUATERNION, self.t)
        return np.array([m.q1, m.q2, m.q3, m.q4])

    def p_ned(self):
        m = self.sim.build_message(px4.MSG_ID_LOCAL_POSITION_NED, self.t)
        return np.array([m.x, m.y, m.z]), np.array([m.vx, m.vy, m.vz])


@pytest.fixture
def h(mavutil, mission):
    return Harness(mavutil, mission)


# ----------------------------------------------------------------------------- conventions
def test_px4_numbers_match_pymavlink(mavutil):
    ml = mavutil.mavlink
    for name in [
        "MAV_TYPE_QUADROTOR",
        "MAV_AUTOPILOT_PX4",
        "MAV_AUTOPILOT_INVALID",
        "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED",
        "MAV_MODE_FLAG_SAFETY_ARMED",
        "MAV_STATE_STANDBY",
        "MAV_STATE_ACTIVE",
        "MAV_CMD_DO_SET_MODE",
        "MAV_CMD_COMPONENT_ARM_DISARM",
        "MAV_CMD_SET_MESSAGE_INTERVAL",
        "MAV_CMD_REQUEST_MESSAGE",
        "MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES",
        "MAV_CMD_NAV_LAND",
        "MAV_CMD_GET_HOME_POSITION",
        "MAV_RESULT_ACCEPTED",
        "MAV_RESULT_TEMPORARILY_REJECTED",
        "MAV_RESULT_DENIED",
        "MAV_RESULT_UNSUPPORTED",
        "MAV_RESULT_FAILED",
        "MAV_FRAME_LOCAL_NED",
        "MAV_FRAME_BODY_FRD",
        "MAV_FRAME_LOCAL_FRD",
        "MAV_ESTIMATOR_TYPE_VISION",
        "MAV_ESTIMATOR_TYPE_MOCAP",
        "MAV_ESTIMATOR_TYPE_AUTOPILOT",
        "MAV_LANDED_STATE_ON_GROUND",
        "MAV_LANDED_STATE_IN_AIR",
        "MAV_PARAM_TYPE_REAL32",
        "MAV_PARAM_TYPE_INT32",
        "ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE",
        "ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE",
        "ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE",
        "ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE",
        "ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE",
        "MAV_PROTOCOL_CAPABILITY_MAVLINK2",
    ]:
        assert getattr(px4, name) == getattr(ml, name), name
    for name in [
        "HEARTBEAT",
        "ATTITUDE_QUATERNION",
        "LOCAL_POSITION_NED",
        "ODOMETRY",
        "AUTOPILOT_VERSION",
        "HOME_POSITION",
        "EXTENDED_SYS_STATE",
        "ATTITUDE_TARGET",
        "SYS_STATUS",
        "PING",
        "SET_MODE",
    ]:
        assert getattr(px4, f"MSG_ID_{name}") == getattr(ml, f"MAVLINK_MSG_ID_{name}"), name


def test_custom_mode_encoding_as_pymavlink_decodes_it(mavutil):
    assert px4.OFFBOARD.custom_mode == 0x00060000 == 393216
    assert px4.HOLD.custom_mode == 0x03040000
    assert px4.decode_custom_mode(0x06040000) == (4, 6)
    for mode, name in [(px4.OFFBOARD, "OFFBOARD"), (px4.HOLD, "LOITER"), (px4.LAND, "LAND"), (px4.POSCTL, "POSCTL")]:
        assert mavutil.interpret_px4_mode(px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode.custom_mode) == name
        # pymavlink's own table of (base, main, sub) for PX4 modes
        _, main, sub = mavutil.px4_map[name]
        assert (mode.main, mode.sub) == (main, sub)
    assert px4.Px4Mode.from_custom_mode(px4.HOLD.custom_mode).name == "AUTO.LOITER"


def test_heartbeat_fields(h):
    hb = h.heartbeat()
    assert (hb.type, hb.autopilot) == (px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4)
    assert hb.base_mode == px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode == px4.HOLD.custom_mode
    assert hb.system_status == px4.MAV_STATE_STANDBY
    h.take_off_in_offboard()
    hb = h.heartbeat()
    assert hb.base_mode == px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | px4.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == 0x00060000
    assert hb.system_status == px4.MAV_STATE_ACTIVE


# ----------------------------------------------------------------------------- commands
def test_every_command_long_gets_one_ack(h):
    # Harness.ack asserts exactly one COMMAND_ACK carrying the same command number
    assert h.ack(12345) == px4.MAV_RESULT_UNSUPPORTED
    assert h.ack(px4.MAV_CMD_NAV_TAKEOFF) == px4.MAV_RESULT_UNSUPPORTED
    assert h.ack(px4.MAV_CMD_SET_MESSAGE_INTERVAL, px4.MSG_ID_ATTITUDE_QUATERNION, 10000) == px4.MAV_RESULT_ACCEPTED
    assert h.ack(px4.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 10000) == px4.MAV_RESULT_FAILED  # no such stream, as PX4
    assert h.ack(px4.MAV_CMD_DO_SET_MODE, 1, px4.MainMode.POSCTL, 0) == px4.MAV_RESULT_DENIED
    assert h.ack(px4.MAV_CMD_DO_SET_MODE, 0, px4.MainMode.AUTO, px4.AutoSubMode.LOITER) == px4.MAV_RESULT_DENIED
    # COMMAND_INT is answered the same way
    (ack,) = h._deliver(h.peer.command_int_encode(1, 1, 0, 12345, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    assert (ack.command, ack.result) == (12345, px4.MAV_RESULT_UNSUPPORTED)
    # broadcast component is ours; another system's command is not answered at all
    assert h.ack(12345, target=(1, 0)) == px4.MAV_RESULT_UNSUPPORTED
    assert h.command(12345, target=(7, 1)) == []


def test_offboard_needs_a_live_setpoint_stream(h):
    assert h.ack(px4.MAV_CMD_DO_SET_MODE, 1, 6, 0) == px4.MAV_RESULT_TEMPORARILY_REJECTED
    h.run(2.1, thrust=0.3, rate_hz=1.0)  # 1 Hz is below PX4's 2 Hz: the last setpoint is 0.1 s old now...
    h.run(0.85)  # ...and 0.95 s old here
    assert h.ack(px4.MAV_CMD_DO_SET_MODE, 1, 6, 0) == px4.MAV_RESULT_TEMPORARILY_REJECTED
    h.run(1.0, thrust=0.3, rate_hz=5.0)
    assert h.ack(px4.MAV_CMD_DO_SET_MODE, 1, 6, 0) == px4.MAV_RESULT_ACCEPTED
    assert h.sim.mode == px4.OFFBOARD


def test_offboard_lost_after_com_of_loss_t_goes_to_hold(h):
    h.take_off_in_offboard(thrust=0.4)
    h.run(0.5, thrust=0.4)
    t_last = h.sim.setpoint.t
    while h.sim.mode == px4.OFFBOARD and h.t < t_last + 3.0:
        h.run(0.001)
    assert h.sim.mode == px4.HOLD
    assert 1.0 < h.t - t_last <= 1.0 + 0.0015
    assert h.heartbeat().custom_mode == 0x03040000


def test_a_late_setpoint_does_not_revive_a_lost_offboard(h):
    h.take_off_in_offboard(thrust=0.4)
    h.t += 1.5  # the clock jumps (no update in between), then a setpoint arrives
    h.setpoint(0.4)
    assert h.sim.mode == px4.HOLD


def test_param_com_of_loss_t_can_be_set(h):
    ml = h.ml
    msg = h.peer.param_set_encode(1, 1, b"COM_OF_LOSS_T", 0.3, ml.MAV_PARAM_TYPE_REAL32)
    (reply,) = h._deliver(msg)
    assert reply.param_id == "COM_OF_LOSS_T" and reply.param_value == pytest.approx(0.3)
    h.take_off_in_offboard(thrust=0.4)
    t_last = h.sim.setpoint.t
    while h.sim.mode == px4.OFFBOARD and h.t < t_last + 3.0:
        h.run(0.001)
    assert 0.3 < h.t - t_last <= 0.3015


def test_arm_disarm_rules(h):
    assert h.ack(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1) == px4.MAV_RESULT_ACCEPTED
    assert h.ack(px4.MAV_CMD_COMPONENT_ARM_DISARM, 0) == px4.MAV_RESULT_ACCEPTED  # on the ground
    h.take_off_in_offboard(thrust=0.5)
    h.run(1.0, thrust=0.5)
    assert not h.sim.landed
    assert h.ack(px4.MAV_CMD_COMPONENT_ARM_DISARM, 0) == px4.MAV_RESULT_DENIED  # in flight
    assert h.sim.armed
    assert h.ack(px4.MAV_CMD_COMPONENT_ARM_DISARM, 0, px4.ARM_DISARM_FORCE_MAGIC) == px4.MAV_RESULT_ACCEPTED
    assert not h.sim.armed
    _, v0 = h.p_ned()
    h.run(0.2, thrust=0.5)  # motors off: setpoints do nothing, the vehicle falls (NED z velocity grows)
    _, v1 = h.p_ned()
    assert v1[2] - v0[2] == pytest.approx(G * 0.2, rel=1e-6)


def test_requests_answered(h):
    r = h.command(px4.MAV_CMD_REQUEST_MESSAGE, px4.MSG_ID_AUTOPILOT_VERSION)
    assert [m.get_type() for m in r] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    assert r[1].capabilities & px4.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    r = h.command(px4.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, target=(1, 42))  # component ignored, as PX4 does
    assert [m.get_type() for m in r] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    r = h.command(px4.MAV_CMD_REQUEST_MESSAGE, px4.MSG_ID_HOME_POSITION)
    assert r[1].get_type() == "HOME_POSITION" and r[1].latitude == 473977420
    assert h.ack(px4.MAV_CMD_REQUEST_MESSAGE, 9999) == px4.MAV_RESULT_UNSUPPORTED


def test_params_read_as_px4_sends_them(mavutil, mission):
    h = Harness(mavutil, mission, true_hover_throttle=0.42)
    (v,) = h._deliver(h.peer.param_request_read_encode(1, 1, b"MPC_THR_HOVER", -1))
    assert v.param_id == "MPC_THR_HOVER" and v.param_type == px4.MAV_PARAM_TYPE_REAL32
    assert v.param_value == pytest.approx(0.42, abs=1e-7)  # a float32 on the wire
    (v,) = h._deliver(h.peer.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1))
    assert v.param_value == pytest.approx(1.0)
    (v,) = h._deliver(h.peer.param_request_read_encode(1, 1, b"COM_OBL_RC_ACT", -1))
    assert v.param_type == px4.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", v.param_value))[0] == 5  # bytewise, as PX4 sends INT32
    (by_index,) = h._deliver(h.peer.param_request_read_encode(1, 1, b"", v.param_index))
    assert by_index.param_id == "COM_OBL_RC_ACT"
    assert h._deliver(h.peer.param_request_read_encode(1, 1, b"NO_SUCH_PARAM", -1)) == []
    listing = h._deliver(h.peer.param_request_list_encode(1, 1))
    assert {m.param_id for m in listing} >= {"MPC_THR_HOVER", "COM_OF_LOSS_T"}
    assert all(m.param_count == len(listing) for m in listing)
    # a vehicle whose parameter is mistuned: reports one value, flies with another
    h2 = Harness(mavutil, mission, true_hover_throttle=0.42, reported_hover_throttle=0.5)
    (v,) = h2._deliver(h2.peer.param_request_read_encode(1, 1, b"MPC_THR_HOVER", -1))
    assert v.param_value == pytest.approx(0.5)


def test_ping_is_echoed(h):
    (pong,) = h._deliver(h.peer.ping_encode(123456, 7, 0, 0))
    assert (pong.time_usec, pong.seq, pong.target_system, pong.target_component) == (123456, 7, 255, 191)
    assert h._deliver(h.peer.ping_encode(123456, 7, 1, 1)) == []  # a reply addressed to us is not echoed


# ----------------------------------------------------------------------------- telemetry rates
def _count(out, mtype):
    return sum(1 for m in out if m.get_type() == mtype)


def test_stream_rates_and_set_message_interval(h):
    h.run(2.0)
    assert _count(h.out, "ATTITUDE_QUATERNION") in (100, 101)
    assert _count(h.out, "LOCAL_POSITION_NED") in (100, 101)
    assert _count(h.out, "ODOMETRY") in (100, 101)
    assert _count(h.out, "HEARTBEAT") in (2, 3)
    assert h.ack(px4.MAV_CMD_SET_MESSAGE_INTERVAL, px4.MSG_ID_ATTITUDE_QUATERNION, 10_000) == px4.MAV_RESULT_ACCEPTED
    assert h.ack(px4.MAV_CMD_SET_MESSAGE_INTERVAL, px4.MSG_ID_LOCAL_POSITION_NED, 1_000) == px4.MAV_RESULT_ACCEPTED
    assert h.ack(px4.MAV_CMD_SET_MESSAGE_INTERVAL, px4.MSG_ID_ODOMETRY, -1) == px4.MAV_RESULT_ACCEPTED
    h.out.clear()
    h.run(2.0)
    assert _count(h.out, "ATTITUDE_QUATERNION") in (200, 201)  # 100 Hz
    assert _count(h.out, "LOCAL_POSITION_NED") in (500, 501)  # 1 kHz asked, 250 Hz is the ceiling
    assert _count(h.out, "ODOMETRY") == 0
    assert h.ack(px4.MAV_CMD_SET_MESSAGE_INTERVAL, px4.MSG_ID_ODOMETRY, 0) == px4.MAV_RESULT_ACCEPTED
    h.out.clear()
    h.run(1.0)
    assert _count(h.out, "ODOMETRY") in (50, 51)  # back to the default


def test_telemetry_time_and_frames(h):
    h.run(1.234)
    m = h.sim.build_message(px4.MSG_ID_ATTITUDE_QUATERNION, h.t)
    assert m.time_boot_ms == 1234
    # on the ground, level, facing east (ENU identity): NED yaw 90 deg
    assert np.allclose(frames.euler_ned_frd([m.q1, m.q2, m.q3, m.q4]), [0.0, 0.0, math.pi / 2])
    odo = h.sim.build_message(px4.MSG_ID_ODOMETRY, h.t)
    assert (odo.frame_id, odo.child_frame_id) == (px4.MAV_FRAME_LOCAL_NED, px4.MAV_FRAME_LOCAL_NED)
    assert odo.estimator_type == px4.MAV_ESTIMATOR_TYPE_AUTOPILOT
    ess = h.sim.build_message(px4.MSG_ID_EXTENDED_SYS_STATE, h.t)
    assert ess.landed_state == px4.MAV_LANDED_STATE_ON_GROUND


# ----------------------------------------------------------------------------- physics through the protocol
def test_thrust_above_hover_climbs_as_the_closed_form(h):
    """tau = thrust g / h_true; from rest on the ground z(t) = (tau - g) t^2 / 2 (NED: down is negative)."""
    thrust = 0.5
    h.take_off_in_offboard(thrust)
    t0 = h.t
    h.run(1.0, thrust=thrust)
    a = thrust * G / 0.35 - G
    p_ned, v_ned = h.p_ned()
    assert -p_ned[2] == pytest.approx(0.5 * a * (h.t - t0) ** 2, rel=1e-6)
    assert -v_ned[2] == pytest.approx(a * (h.t - t0), rel=1e-6)
    assert np.allclose(p_ned[:2], 0.0, atol=1e-9)


def test_true_hover_throttle_differs_from_the_missions(mavutil, mission):
    """Thrust-model mismatch: the mission assumes 0.35, the vehicle truly hovers at 0.4."""
    h = Harness(mavutil, mission, true_hover_throttle=0.4)
    h.take_off_in_offboard(0.35)
    h.run(1.0, thrust=0.35)
    assert h.sim.landed and h.p_ned()[0][2] == 0.0  # 0.35 g / 0.4 < g: stays on the ground
    h.setpoint(0.45)
    t0 = h.t
    h.run(1.0, thrust=0.45)
    assert -h.p_ned()[0][2] == pytest.approx(0.5 * (0.45 / 0.4 - 1.0) * G * (h.t - t0) ** 2, rel=1e-6)


def test_positive_frd_roll_rate_rolls_right(h):
    h.take_off_in_offboard(0.5)
    h.run(0.5, thrust=0.5)
    p0, _ = h.p_ned()
    right0 = quat_to_rot(h.q_ned_frd())[:, 1]  # FRD +y (right wing) in NED
    h.setpoint(0.5, (0.4, 0.0, 0.0))
    t0 = h.t
    h.run(0.5, thrust=0.5, rates_frd=(0.4, 0.0, 0.0))
    roll, pitch, yaw = frames.euler_ned_frd(h.q_ned_frd())
    assert roll == pytest.approx(
        0.4 * (h.t - t0), abs=1e-7
    )  # right wing down, at the commanded rate (float32 on the wire)
    assert pitch == pytest.approx(0.0, abs=1e-9) and yaw == pytest.approx(math.pi / 2, abs=1e-9)
    m = h.sim.build_message(px4.MSG_ID_ATTITUDE_QUATERNION, h.t)
    assert m.rollspeed == pytest.approx(0.4)
    h.run(0.5, thrust=0.5)
    p1, _ = h.p_ned()
    assert (p1 - p0) @ right0 > 0.01  # drifts to its right (facing east: south, NED x decreasing)
    assert p1[0] < p0[0]


def test_positive_frd_pitch_rate_raises_the_nose(h):
    h.take_off_in_offboard(0.5)
    h.run(0.5, thrust=0.5)
    p0, _ = h.p_ned()
    forward0 = quat_to_rot(h.q_ned_frd())[:, 0]  # FRD +x (nose) in NED
    h.setpoint(0.5, (0.0, 0.5, 0.0))
    t0 = h.t
    h.run(0.4, thrust=0.5, rates_frd=(0.0, 0.5, 0.0))
    roll, pitch, yaw = frames.euler_ned_frd(h.q_ned_frd())
    assert pitch == pytest.approx(0.5 * (h.t - t0), abs=1e-7) and roll == pytest.approx(0.0, abs=1e-9)
    h.run(0.5, thrust=0.5)
    p1, _ = h.p_ned()
    assert (p1 - p0) @ forward0 < -0.01  # nose up tilts the thrust backwards: it drifts back (west)


def test_positive_frd_yaw_rate_turns_clockwise(h):
    h.take_off_in_offboard(0.5)
    h.setpoint(0.5, (0.0, 0.0, 0.5))
    t0 = h.t
    h.run(0.6, thrust=0.5, rates_frd=(0.0, 0.0, 0.5))
    yaw = frames.euler_ned_frd(h.q_ned_frd())[2]
    assert yaw == pytest.approx(math.pi / 2 + 0.5 * (h.t - t0), abs=1e-9)  # from east towards south


def test_setpoints_act_only_in_offboard_and_armed(h):
    # disarmed, in OFFBOARD, streaming full thrust: nothing moves
    h.run(0.3, thrust=0.9)
    assert h.ack(px4.MAV_CMD_DO_SET_MODE, 1, 6, 0) == px4.MAV_RESULT_ACCEPTED
    h.run(1.0, thrust=0.9)
    assert np.all(h.p_ned()[0] == 0.0) and np.all(h.p_ned()[1] == 0.0)
    # armed in Hold on the ground: setpoints are proof of life only, the vehicle idles
    assert h.ack(px4.MAV_CMD_DO_SET_MODE, 1, 4, 3) == px4.MAV_RESULT_ACCEPTED
    assert h.ack(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1) == px4.MAV_RESULT_ACCEPTED
    h.run(1.0, thrust=0.9, rates_frd=(1.0, 0.0, 0.0))
    assert h.sim.landed and np.all(h.p_ned()[0] == 0.0)
    assert np.allclose(frames.euler_ned_frd(h.q_ned_frd())[:2], 0.0)


def test_type_mask_and_target_rules(h):
    h.run(0.2)
    sim = h.sim
    n_ok, n_bad = sim.stats.setpoints, sim.stats.setpoints_rejected
    h.setpoint(0.5, mask=128 | 1)  # roll rate ignored: PX4's rate path is off, attitude ignored too -> nothing
    h.setpoint(math.nan)  # non-finite: rejected (safer than current PX4)
    h.setpoint(0.5, (math.inf, 0.0, 0.0))
    h.setpoint(0.5, target=(2, 1))  # another vehicle's
    h.setpoint(0.5, target=(1, 5))  # another component
    assert sim.stats.setpoints == n_ok and sim.stats.setpoints_rejected == n_bad + 5
    assert h.ack(px4.MAV_CMD_DO_SET_MODE, 1, 6, 0) == px4.MAV_RESULT_TEMPORARILY_REJECTED  # none was proof of life
    h.setpoint(0.5, target=(0, 0))  # broadcast is accepted
    assert sim.stats.setpoints == n_ok + 1
    assert h.ack(px4.MAV_CMD_DO_SET_MODE, 1, 6, 0) == px4.MAV_RESULT_ACCEPTED


def test_throttle_ignore_keeps_offboard_alive_with_zero_thrust(h):
    h.take_off_in_offboard(0.5)
    h.run(1.0, thrust=0.5)
    _, v0 = h.p_ned()
    mask = px4.TYPE_MASK_BODY_RATES_THRUST | px4.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
    h.run(0.5, thrust=0.5, mask=mask)
    _, v1 = h.p_ned()
    assert h.sim.mode == px4.OFFBOARD  # still proof of life, as PX4 before PR 27627
    # thrust 0: free fall
    assert v1[2] - v0[2] == pytest.approx(G * 0.5, rel=1e-6)


def test_yaw_rate_ignored_keeps_the_current_yaw_rate(h):
    h.take_off_in_offboard(0.5)
    h.run(0.4, thrust=0.5, rates_frd=(0.0, 0.0, 0.5))
    yaw0 = frames.euler_ned_frd(h.q_ned_frd())[2]
    t0 = h.t
    mask = px4.TYPE_MASK_BODY_RATES_THRUST | px4.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
    h.run(0.4, thrust=0.5, rates_frd=(0.0, 0.0, -3.0), mask=mask)
    assert frames.euler_ned_frd(h.q_ned_frd())[2] == pytest.approx(yaw0 + 0.5 * (h.t - t0), abs=1e-6)


def test_attitude_path_turns_to_the_target(h):
    h.take_off_in_offboard(0.45)
    q_north = [1.0, 0.0, 0.0, 0.0]  # level, facing north in NED
    mask = 7  # rates ignored, attitude used
    end = h.t + 2.0
    while h.t < end:
        h.setpoint(0.45, mask=mask, q=q_north)
        h.run(0.02)
    roll, pitch, yaw = frames.euler_ned_frd(h.q_ned_frd())
    assert abs(yaw) < math.radians(1.0) and abs(roll) < 1e-3 and abs(pitch) < 1e-3


def test_hold_holds_and_land_lands(h):
    h.take_off_in_offboard(0.4)
    h.run(1.0, thrust=0.4)
    h.run(1.05)  # stream stops -> Hold
    assert h.sim.mode == px4.HOLD
    p_hold = h.sim.onboard.p_hold_enu.copy()
    h.run(6.0)
    st = h.sim.state
    assert np.linalg.norm(st.p - p_hold) < 0.02 and np.linalg.norm(st.v) < 0.02
    assert h.ack(px4.MAV_CMD_NAV_LAND) == px4.MAV_RESULT_ACCEPTED
    assert h.heartbeat().custom_mode == px4.LAND.custom_mode
    h.run(2.0)
    assert h.sim.state.v[2] == pytest.approx(-0.7, abs=0.02)  # MPC_LAND_SPEED
    ess = h.sim.build_message(px4.MSG_ID_EXTENDED_SYS_STATE, h.t)
    assert ess.landed_state == px4.MAV_LANDED_STATE_LANDING
    h.run(p_hold[2] / 0.7)
    assert h.sim.landed and h.sim.armed
    h.run(2.1)  # COM_DISARM_LAND
    assert not h.sim.armed and h.heartbeat().system_status == px4.MAV_STATE_STANDBY


def test_a_mission_starting_in_the_air_boots_armed_and_holding(mavutil, mission):
    from gameflight.config.sitl import InitialState

    airborne = mission.model_copy(
        update={"sitl": mission.sitl.model_copy(update={"initial_state": InitialState(position=(0.0, 0.0, 2.0))})}
    )
    h = Harness(mavutil, airborne)
    assert h.sim.armed and not h.sim.landed and h.sim.mode == px4.HOLD
    h.run(3.0)
    assert np.linalg.norm(h.sim.state.p - [0.0, 0.0, 2.0]) < 1e-3  # hovering where it started


# ----------------------------------------------------------------------------- the dialect
def test_px4_dialect_maps_roles_to_px4_modes_and_their_encoding():
    from gameflight.vehicle_sim.dialect import Role, SimParam
    from gameflight.vehicle_sim.px4 import PX4

    assert PX4.heartbeat_custom_mode(PX4.mode_for(Role.EXTERNAL)) == 0x00060000
    assert PX4.heartbeat_custom_mode(PX4.mode_for(Role.HOLD)) == 0x03040000
    assert PX4.heartbeat_custom_mode(PX4.mode_for(Role.LAND)) == 0x06040000
    for role in (Role.EXTERNAL, Role.HOLD, Role.LAND):
        mode = PX4.mode_for(role)
        assert PX4.role_of(mode) == role
        assert PX4.mode_from_custom_mode(PX4.heartbeat_custom_mode(mode)) == mode
    assert PX4.mode_from_command(6.0, 0.0) == px4.OFFBOARD and PX4.mode_from_command(4.0, 3.0) == px4.HOLD
    assert PX4.role_of(px4.POSCTL) == Role.OTHER and PX4.mode_name(px4.HOLD) == "AUTO.LOITER"
    # PX4 sends INT32 parameters bytewise in the float field
    assert struct.unpack("<i", struct.pack("<f", PX4.param_wire_value(SimParam(5, is_int=True))))[0] == 5
    assert PX4.param_wire_value(SimParam(0.35)) == 0.35


def test_another_dialect_changes_the_rules_without_touching_the_protocol(mavutil, mission):
    """A GUIDED-like dialect (no proof of life needed to enter, LAND on stream loss) plugs into the same
    state machine."""
    from gameflight.config.vehicle_sim import VehicleSimOptions
    from gameflight.vehicle_sim.dialect import Role
    from gameflight.vehicle_sim.px4 import Px4SimDialect

    class Guidedish(Px4SimDialect):
        external_needs_stream = False
        arm_in_external_needs_stream = False
        stream_loss_role = Role.LAND

    ml = mavutil.mavlink
    h = Harness(mavutil, mission)
    h.sim = build_vehicle_sim(
        mission, VehicleSimOptions(), ml.MAVLink(None, srcSystem=1, srcComponent=1), dialect=Guidedish()
    )
    assert h.ack(px4.MAV_CMD_DO_SET_MODE, 1, px4.MainMode.OFFBOARD, 0) == px4.MAV_RESULT_ACCEPTED  # no stream yet
    assert h.ack(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1) == px4.MAV_RESULT_ACCEPTED
    h.run(0.5, thrust=0.5)
    assert h.sim.mode == px4.OFFBOARD and not h.sim.landed
    h.run(1.2)  # the stream stops: after COM_OF_LOSS_T (1 s) this dialect lands
    assert h.sim.mode == px4.LAND
