"""Pose sources of ``gameflight fly``: the UDP packet, mocap (mock), MAVLink telemetry."""

from __future__ import annotations

import math
import socket
import struct
import time

import numpy as np
import pytest

from gameflight.errors import InputError
from gameflight.pose import sources as pz


def _send(addr, data: bytes) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(data, addr)


def _poll_until(src, n_expected: int, timeout: float = 2.0):
    got = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and src.stats.received + src.stats.dropped_total < n_expected:
        p = src.poll()
        if p is not None:
            got.append(p)
        time.sleep(0.002)
    return got


# ----------------------------------------------------------------- packet


def test_packet_layout_is_the_documented_little_endian_struct():
    data = pz.pack_pose_packet(7, 123456789, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0))
    assert len(data) == 44
    # docs/pose-feed.md: magic "GF", version, flags, uint32 seq, uint64 time_usec, 3 f32 position, 4 f32 quaternion
    assert data[:2] == b"GF" and data[2] == 1 and data[3] == 0
    assert struct.unpack_from("<I", data, 4)[0] == 7
    assert struct.unpack_from("<Q", data, 8)[0] == 123456789
    assert struct.unpack_from("<3f", data, 16) == (1.0, 2.0, 3.0)
    with_v = pz.pack_pose_packet(8, 1, (0, 0, 0), (1, 0, 0, 0), v=(0.5, -0.25, 2.0), ned=True)
    assert len(with_v) == 56 and with_v[3] == pz.FLAG_VELOCITY | pz.FLAG_NED
    assert struct.unpack_from("<3f", with_v, 44) == (0.5, -0.25, 2.0)


def test_packet_round_trip():
    pkt = pz.parse_pose_packet(pz.pack_pose_packet(3, 10, (1.5, -2.0, 0.25), (0.5, 0.5, 0.5, 0.5), v=(1, 2, 3)))
    assert pkt.seq == 3 and pkt.time_usec == 10 and not pkt.ned
    np.testing.assert_allclose(pkt.p, [1.5, -2.0, 0.25])
    np.testing.assert_allclose(pkt.q, [0.5, 0.5, 0.5, 0.5])
    np.testing.assert_allclose(pkt.v, [1, 2, 3])


@pytest.mark.parametrize(
    "mutate, reason",
    [
        (lambda d: d[:-1], "length"),
        (lambda d: d + b"\x00" * 12, "length"),  # 56 bytes without the velocity flag
        (lambda d: b"XY" + d[2:], "magic"),
        (lambda d: d[:2] + b"\x02" + d[3:], "version"),
        (lambda d: d[:3] + b"\x80" + d[4:], "flags"),
        (lambda d: d[:16] + struct.pack("<f", math.nan) + d[20:], "not finite"),
        (lambda d: d[:28] + struct.pack("<f", math.inf) + d[32:], "not finite"),
        (lambda d: d[:28] + struct.pack("<4f", 2.0, 0.0, 0.0, 0.0), "quaternion"),
    ],
)
def test_bad_packets_are_refused_with_their_reason(mutate, reason):
    good = pz.pack_pose_packet(1, 1000, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0))
    with pytest.raises(pz.PacketError) as exc:
        pz.parse_pose_packet(mutate(good))
    assert exc.value.reason == reason


def test_nan_velocity_is_refused():
    data = pz.pack_pose_packet(1, 1, (0, 0, 0), (1, 0, 0, 0), v=(0.0, math.nan, 0.0))
    with pytest.raises(pz.PacketError, match="not finite"):
        pz.parse_pose_packet(data)


# ----------------------------------------------------------------- udp source


def test_udp_source_converts_ned_and_counts_drops():
    src = pz.UdpPoseSource("127.0.0.1", 0)
    try:
        addr = src.address
        # NED position (1, 2, -3) is ENU (2, 1, 3); level facing north in NED (identity FRD->NED) is yaw +90 deg in ENU
        _send(addr, pz.pack_pose_packet(1, 1_000, (1, 2, -3), (1, 0, 0, 0), v=(0.5, 0.0, -1.0), ned=True))
        _send(addr, b"garbage")
        _send(addr, pz.pack_pose_packet(2, 900, (0, 0, 0), (1, 0, 0, 0)))  # older stamp
        bad = bytearray(pz.pack_pose_packet(3, 2_000, (0, 0, 0), (1, 0, 0, 0)))
        bad[16:20] = struct.pack("<f", math.nan)
        _send(addr, bytes(bad))
        got = _poll_until(src, 4)
        assert len(got) == 1
        pose = got[0]
        np.testing.assert_allclose(pose.p, [2.0, 1.0, 3.0])
        np.testing.assert_allclose(pose.v, [0.0, 0.5, 1.0])
        h = math.sqrt(0.5)
        assert np.allclose(pose.q, [h, 0, 0, h]) or np.allclose(pose.q, [-h, 0, 0, -h])
        assert pose.velocity_measured
        assert src.stats.received == 1
        assert src.stats.dropped == {"length": 1, "out of order": 1, "not finite": 1}
    finally:
        src.close()


def test_udp_source_estimates_velocity_when_absent():
    src = pz.UdpPoseSource("127.0.0.1", 0, window=5, polyorder=1)
    try:
        v_true = np.array([0.4, -0.2, 0.1])
        for k in range(8):
            t = 0.005 * k
            _send(src.address, pz.pack_pose_packet(k, int(round(t * 1e6)), v_true * t, (1, 0, 0, 0)))
            time.sleep(0.001)
        _poll_until(src, 8)
        assert src.stats.received == 8
        assert not src.latest.velocity_measured
        np.testing.assert_allclose(src.latest.v, v_true, atol=1e-5)  # float32 positions
    finally:
        src.close()


def test_pose_source_specs():
    with pytest.raises(InputError):
        pz.make_pose_source("serial:/dev/null")
    with pytest.raises(InputError):
        pz.make_pose_source("udp://127.0.0.1")
    assert isinstance(pz.make_pose_source("mavlink"), pz.MavlinkPoseSource)


# ----------------------------------------------------------------- mocap (mock)


def test_mocap_mock_source_gives_the_body_pose_at_its_rate():
    src = pz.make_pose_source("mocap:mock://?rigid_bodies=cf1(1,2,0.5,1,0,0,0)&frequency=100&rigid_body=cf1")
    try:
        t0 = time.monotonic()
        while src.stats.received < 10 and time.monotonic() - t0 < 3.0:
            src.poll()
            time.sleep(0.005)
        elapsed = time.monotonic() - t0
        assert src.stats.received >= 10
        assert elapsed > 0.05  # ten frames at 100 Hz cannot arrive at once
        pose = src.latest
        np.testing.assert_allclose(pose.p, [1.0, 2.0, 0.5], atol=1e-6)
        np.testing.assert_allclose(pose.q, [1, 0, 0, 0])
        np.testing.assert_allclose(pose.v, 0.0, atol=1e-6)  # a body at rest
        assert not pose.velocity_measured
    finally:
        src.close()


def test_mocap_mock_in_ned_is_converted_and_missing_body_is_counted():
    src = pz.MocapPoseSource("mock", {"rigid_bodies": "cf1(1,2,-0.5,1,0,0,0)", "frequency": "200"}, frame="ned")
    other = pz.MocapPoseSource("mock", {"rigid_bodies": "cf1(0,0,0,1,0,0,0)", "frequency": "200"}, rigid_body="cf9")
    try:
        t0 = time.monotonic()
        while (src.latest is None or other.stats.dropped_total < 3) and time.monotonic() - t0 < 3.0:
            src.poll()
            other.poll()
            time.sleep(0.005)
        np.testing.assert_allclose(src.latest.p, [2.0, 1.0, 0.5], atol=1e-6)
        assert other.latest is None and other.stats.dropped.get("rigid body not seen", 0) >= 3
    finally:
        src.close()
        other.close()


# ----------------------------------------------------------------- mavlink


def _mav():
    import os

    os.environ["MAVLINK20"] = "1"
    from pymavlink.dialects.v20 import common

    return common.MAVLink(None, srcSystem=1, srcComponent=1)


def test_mavlink_source_pairs_position_with_attitude():
    mav = _mav()
    src = pz.MavlinkPoseSource("local_position")
    pos = mav.local_position_ned_encode(1000, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3)
    assert src.feed(pos, 1.0) is None and src.stats.dropped == {"no attitude yet": 1}
    # 30 deg right roll in NED/FRD
    c, s = math.cos(math.radians(15)), math.sin(math.radians(15))
    src.feed(mav.attitude_quaternion_encode(1000, c, s, 0.0, 0.0, 0, 0, 0), 1.0)
    pose = src.feed(pos, 1.01)
    np.testing.assert_allclose(pose.p, [2.0, 1.0, 3.0])
    np.testing.assert_allclose(pose.v, [0.2, 0.1, 0.3])
    # right wing down: the FLU body y axis (left wing) points up in the world
    from gameflight.core.quat import quat_to_rot

    y_left = quat_to_rot(pose.q)[:, 1]
    assert y_left[2] == pytest.approx(math.sin(math.radians(30)), abs=1e-9)
    assert src.poll() is pose and src.poll() is None


def test_mavlink_odometry_with_body_velocity_is_rotated_into_the_world():
    mav = _mav()
    src = pz.MavlinkPoseSource("odometry")
    # heading east in NED (yaw +90 deg about NED z) = facing ENU x: identity in ENU/FLU
    h = math.sqrt(0.5)
    cov = [math.nan] + [0.0] * 20
    msg = mav.odometry_encode(5_000_000, 1, 12, 1.0, 2.0, -3.0, [h, 0.0, 0.0, h], 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, cov, cov)
    pose = src.feed(msg, 2.0)
    np.testing.assert_allclose(pose.p, [2.0, 1.0, 3.0])
    np.testing.assert_allclose(pose.q, [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pose.v, [1.0, 0.0, 0.0], atol=1e-12)  # forward in the body = east = ENU x
    assert pose.t_source == pytest.approx(5.0)
    bad = mav.odometry_encode(1, 8, 12, 0, 0, 0, [1.0, 0, 0, 0], 0, 0, 0, 0, 0, 0, cov, cov)  # MAV_FRAME_BODY_NED
    assert src.feed(bad, 2.1) is None and src.stats.dropped == {"bad odometry": 1}
