"""The flyer's MAVLink side on a real loopback socket: what SET_ATTITUDE_TARGET and the forwarded ODOMETRY carry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gameflight.core.quat import quat_to_rot
from gameflight.flight.autopilot import AutopilotLink
from gameflight.flight.failsafe import Setpoint
from gameflight.flight.mavsdk_backend import mavsdk_url
from gameflight.pose.base import Pose
from gameflight.link import px4
from gameflight.link.connection import MavConnection


@pytest.fixture()
def pair():
    """A flyer link (udpout) and a peer standing in for the autopilot (udpin, system 1 component 1)."""
    peer = MavConnection("udpin:127.0.0.1:0", source_system=1, source_component=1)
    conn = MavConnection(f"udpout:127.0.0.1:{peer.local_port}")
    link = AutopilotLink(conn)
    link.target = (1, 1)
    try:
        yield link, peer
    finally:
        conn.close()
        peer.close()


def test_setpoint_on_the_wire_is_type_mask_128_frd_rates_and_raw_thrust(pair):
    link, peer = pair
    link.send_setpoint(Setpoint(0.42, np.array([0.1, -0.2, 0.3])))
    m = peer.recv_match("SET_ATTITUDE_TARGET", timeout=2.0)
    assert m is not None
    assert m.type_mask == 128 and (m.target_system, m.target_component) == (1, 1)
    assert list(m.q) == [1.0, 0.0, 0.0, 0.0]
    assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate) == pytest.approx((0.1, -0.2, 0.3), abs=1e-7)
    assert m.thrust == pytest.approx(0.42, abs=1e-7)
    assert m.get_srcSystem() == 255 and m.get_srcComponent() == px4.MAV_COMP_ID_ONBOARD_COMPUTER


def test_a_non_finite_setpoint_never_leaves(pair):
    link, peer = pair
    with pytest.raises(ValueError):
        link.send_setpoint(Setpoint(math.nan, np.zeros(3)))
    with pytest.raises(ValueError):
        link.send_setpoint(Setpoint(0.4, np.array([0.0, math.inf, 0.0])))
    assert peer.recv_match("SET_ATTITUDE_TARGET", timeout=0.3) is None


def test_forwarded_pose_is_vision_odometry_in_ned(pair):
    link, peer = pair
    yaw = math.radians(30)  # ENU yaw 30 deg = heading 60 deg in NED
    q_enu = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    v_enu = np.array([1.0, 2.0, 0.5])
    link.forward_pose(Pose(12.5, np.array([1.0, 2.0, 3.0]), v_enu, q_enu), rate_hz=50.0)
    link.forward_pose(Pose(12.51, np.array([9.0, 9.0, 9.0]), v_enu, q_enu), rate_hz=50.0)  # within 20 ms: skipped
    m = peer.recv_match("ODOMETRY", timeout=2.0)
    assert m is not None and peer.recv_match("ODOMETRY", timeout=0.3) is None
    assert m.estimator_type == px4.MAV_ESTIMATOR_TYPE_VISION
    assert (m.frame_id, m.child_frame_id) == (px4.MAV_FRAME_LOCAL_NED, px4.MAV_FRAME_BODY_FRD)
    assert (m.x, m.y, m.z) == pytest.approx((2.0, 1.0, -3.0))  # x_ned = y_enu, y_ned = x_enu, z_ned = -z_enu
    w, x, y, z = m.q
    heading = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    assert math.degrees(heading) == pytest.approx(60.0, abs=1e-4)
    # body FRD velocity: the world velocity seen from the body (FLU), then y and z flipped
    v_flu = quat_to_rot(q_enu).T @ v_enu
    assert (m.vx, m.vy, m.vz) == pytest.approx((v_flu[0], -v_flu[1], -v_flu[2]), abs=1e-6)
    assert math.isnan(m.pose_covariance[0])
    assert m.time_usec == 12_500_000


@pytest.mark.parametrize(
    "url, expected",
    [("udpin:127.0.0.1:14540", "udpin://127.0.0.1:14540"), ("udpout:10.0.0.2:14550", "udpout://10.0.0.2:14550"), ("tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760"), ("/dev/ttyACM0:921600", "serial:///dev/ttyACM0:921600")],
)
def test_mavsdk_url_spelling(url, expected):
    assert mavsdk_url(url) == expected
