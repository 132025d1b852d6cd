"""Issue 11 item 2: telemetry that waited in the socket carries its arrival time, not the instant it was read.

Before: poses were stamped when the loop read them, so after a stopped flyer woke up
the poses of the whole pause looked a few ms old (its CSV logged 0.5-25 ms for poses
about 0.45 s old). Now the kernel stamps each datagram (SO_TIMESTAMPNS) and the stamp
is carried to the pose. Real UDP sockets on 127.0.0.1; the sleeps only make the data
older, so load cannot break the bounds.
"""

from __future__ import annotations

import socket
import struct
import sys
import time

import numpy as np
import pytest

from gameflight.flight.autopilot import AutopilotLink
from gameflight.link import px4
from gameflight.link.arrival import arrival_monotonic, enable_kernel_timestamps, recv_stamped
from gameflight.link.connection import MavConnection, mavlink_module
from gameflight.link.pose_wire import pack_pose_packet
from gameflight.pose.mavlink import MavlinkPoseSource
from gameflight.pose.udp import UdpPoseSource
from support.procs import free_udp_port

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SO_TIMESTAMPNS is Linux's")

WAIT_S = 0.3


@pytest.fixture(scope="module", autouse=True)
def kernel_stamping_live():
    """Linux turns receive timestamps on for the whole stack when the first socket asks, through deferred work
    (the netstamp static key): until that work has run, a datagram gets no stamp on arrival and is stamped when
    read. A flyer's socket is opened seconds before its flight; a test sends at once. So: keep one socket with the
    option for the module, and wait until a probe datagram carries its arrival (a loaded machine runs the
    deferred work late)."""
    rx, tx = _pair()
    assert enable_kernel_timestamps(rx)
    deadline = time.monotonic() + 20.0
    try:
        while True:
            tx.sendto(b"probe", rx.getsockname())
            time.sleep(0.05)
            _data, _addr, wall = recv_stamped(rx)
            if wall is not None and time.time() - wall >= 0.04:
                break
            assert time.monotonic() < deadline, "the kernel never stamped a datagram on arrival"
        yield
    finally:
        rx.close()
        tx.close()


def _pair():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    return rx, tx


def test_the_kernel_stamp_is_the_arrival_not_the_read():
    rx, tx = _pair()
    try:
        assert enable_kernel_timestamps(rx)
        sent_wall = time.time()
        tx.sendto(b"hello", rx.getsockname())
        time.sleep(WAIT_S)
        read_wall = time.time()
        data, _addr, wall = recv_stamped(rx)
        assert data == b"hello"
        assert wall is not None
        assert sent_wall - 0.01 <= wall <= sent_wall + 0.1  # when it entered the socket
        assert read_wall - wall >= WAIT_S - 0.01  # not when it was read
    finally:
        rx.close()
        tx.close()


def test_arrival_monotonic_takes_the_age_off_now_and_refuses_clock_steps():
    assert arrival_monotonic(100.0, now_monotonic=50.0, now_wall=100.25) == pytest.approx(49.75)
    assert arrival_monotonic(None, now_monotonic=50.0, now_wall=100.0) == 50.0
    assert arrival_monotonic(101.0, now_monotonic=50.0, now_wall=100.0) == 50.0  # from the future: a clock step
    assert arrival_monotonic(0.0, now_monotonic=50.0, now_wall=1e9) == 50.0  # years old: a clock step


def test_mavlink_telemetry_that_waited_carries_its_age_into_the_pose():
    """LOCAL_POSITION_NED + ATTITUDE_QUATERNION sent, left 0.3 s in fly's socket, then read: the pose is 0.3 s old."""
    port = free_udp_port()
    conn = MavConnection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    assert conn.kernel_timestamps
    source = MavlinkPoseSource("local_position")
    link = AutopilotLink(conn, mavlink_pose=source)
    mav = mavlink_module().mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        frames = [
            mav.heartbeat_encode(px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4, 1, 0, px4.MAV_STATE_STANDBY).pack(mav),
            mav.attitude_quaternion_encode(1000, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav),
            mav.local_position_ned_encode(1000, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0).pack(mav),
        ]
        for f in frames:
            tx.sendto(bytes(f), ("127.0.0.1", port))
        time.sleep(WAIT_S)
        link.poll()
        now = time.monotonic()
        assert source.latest is not None
        assert np.allclose(source.latest.p, [2.0, 1.0, 3.0])  # NED -> ENU
        age = now - source.latest.t
        assert WAIT_S - 0.01 <= age <= WAIT_S + 5.0, age  # stamped at read it was ~0
        assert conn.last_arrival_wall_s is not None
    finally:
        tx.close()
        conn.close()


def test_a_udp_pose_packet_that_waited_carries_its_age():
    port = free_udp_port()
    source = UdpPoseSource("127.0.0.1", port)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert source.kernel_timestamps
        pkt = pack_pose_packet(1, int(time.monotonic() * 1e6), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0), ned=True)
        tx.sendto(pkt, ("127.0.0.1", port))
        time.sleep(WAIT_S)
        pose = source.poll()
        now = time.monotonic()
        assert pose is not None
        assert now - pose.t >= WAIT_S - 0.01
    finally:
        tx.close()
        source.close()


def test_struct_layout_is_the_timespec_of_64_bit_linux():
    assert struct.calcsize("@ll") == 16
