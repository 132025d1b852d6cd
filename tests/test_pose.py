"""Pose sources of ``gameflight fly``: udp (a real socket), mocap (the package's mock system), MAVLink telemetry,
and the ``fly.pose`` specs that build them."""

from __future__ import annotations

import math
import socket
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from gameflight.config.fly import FlyConfig, MavlinkPoseSpec, MocapPoseSpec, UdpPoseSpec, parse_pose_spec
from gameflight.core.estimation import SavitzkyGolayVelocity
from gameflight.errors import InputError, LinkError
from gameflight.link.pose_wire import pack_pose_packet
from gameflight.pose.mavlink import MavlinkPoseSource
from gameflight.pose.mocap import MocapPoseSource
from gameflight.pose.udp import UdpPoseSource

#: real processes, real sockets or wall-clock bounds: the xdist group "realtime" (tests/conftest.py)
pytestmark = pytest.mark.realtime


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


# ----------------------------------------------------------------- udp source


def test_udp_source_converts_ned_and_counts_drops():
    src = UdpPoseSource("127.0.0.1", 0)
    try:
        addr = src.address
        # NED position (1, 2, -3) is ENU (2, 1, 3); level facing north in NED (identity FRD->NED) is yaw +90 deg in ENU
        _send(addr, pack_pose_packet(1, 1_000, (1, 2, -3), (1, 0, 0, 0), v=(0.5, 0.0, -1.0), ned=True))
        _send(addr, b"garbage")
        _send(addr, pack_pose_packet(2, 900, (0, 0, 0), (1, 0, 0, 0)))  # older stamp
        bad = bytearray(pack_pose_packet(3, 2_000, (0, 0, 0), (1, 0, 0, 0)))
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
    src = UdpPoseSource("127.0.0.1", 0, velocity=SavitzkyGolayVelocity(window=5, polyorder=1))
    try:
        v_true = np.array([0.4, -0.2, 0.1])
        for k in range(8):
            t = 0.005 * k
            _send(src.address, pack_pose_packet(k, int(round(t * 1e6)), v_true * t, (1, 0, 0, 0)))
            time.sleep(0.001)
        _poll_until(src, 8)
        assert src.stats.received == 8
        assert not src.latest.velocity_measured
        np.testing.assert_allclose(src.latest.v, v_true, atol=1e-5)  # float32 positions
    finally:
        src.close()


# ----------------------------------------------------------------- mocap (mock)


def test_mocap_mock_source_gives_the_body_pose_at_its_rate():
    src = parse_pose_spec("mocap:mock://?rigid_bodies=cf1(1,2,0.5,1,0,0,0)&frequency=100&rigid_body=cf1").build()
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
    src = MocapPoseSource("mock", {"rigid_bodies": "cf1(1,2,-0.5,1,0,0,0)", "frequency": "200"}, frame="ned")
    other = MocapPoseSource("mock", {"rigid_bodies": "cf1(0,0,0,1,0,0,0)", "frequency": "200"}, rigid_body="cf9")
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
    src = MavlinkPoseSource("local_position")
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
    src = MavlinkPoseSource("odometry")
    # heading east in NED (yaw +90 deg about NED z) = facing ENU x: identity in ENU/FLU
    h = math.sqrt(0.5)
    cov = [math.nan] + [0.0] * 20
    msg = mav.odometry_encode(
        5_000_000, 1, 12, 1.0, 2.0, -3.0, [h, 0.0, 0.0, h], 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, cov, cov
    )
    pose = src.feed(msg, 2.0)
    np.testing.assert_allclose(pose.p, [2.0, 1.0, 3.0])
    np.testing.assert_allclose(pose.q, [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pose.v, [1.0, 0.0, 0.0], atol=1e-12)  # forward in the body = east = ENU x
    assert pose.t_source == pytest.approx(5.0)
    bad = mav.odometry_encode(1, 8, 12, 0, 0, 0, [1.0, 0, 0, 0], 0, 0, 0, 0, 0, 0, cov, cov)  # MAV_FRAME_BODY_NED
    assert src.feed(bad, 2.1) is None and src.stats.dropped == {"bad odometry": 1}


# ----------------------------------------------------------------- fly.pose specs


@pytest.mark.parametrize(
    "text, typed",
    [
        ("mavlink", {"kind": "mavlink"}),
        ("udp://127.0.0.1:5005", {"kind": "udp", "host": "127.0.0.1", "port": 5005}),
        ("mocap:vicon://10.0.0.2", {"kind": "mocap", "system": "vicon", "host": "10.0.0.2"}),
        (
            "mocap:mock://?rigid_bodies=cf1(1,2,0.5,1,0,0,0)&frequency=100&rigid_body=cf1",
            {
                "kind": "mocap",
                "system": "mock",
                "options": {"rigid_bodies": "cf1(1,2,0.5,1,0,0,0)", "frequency": 100},
                "rigid_body": "cf1",
            },
        ),
    ],
)
def test_pose_text_and_typed_form_are_the_same_spec(text, typed):
    spec = parse_pose_spec(text)
    assert spec == parse_pose_spec(typed) == FlyConfig(pose=typed).pose == FlyConfig(pose=text).pose
    assert str(spec) == text  # what the flyer prints and logs
    cfg = FlyConfig(pose=text)
    assert FlyConfig.model_validate(cfg.model_dump()) == cfg  # flight_config re-validates a dumped section
    assert parse_pose_spec(spec) is spec


@pytest.mark.parametrize(
    "text, message",
    [  # the messages of parse_pose_spec before the specs were typed (tests/test_fly_cli.py checks them on the CLI)
        (
            "serial:/dev/null",
            "unknown pose source 'serial:/dev/null': use mavlink, udp://HOST:PORT or mocap:TYPE://HOST",
        ),
        ("MAVLINK", "unknown pose source 'MAVLINK': use mavlink, udp://HOST:PORT or mocap:TYPE://HOST"),
        ("udp://127.0.0.1", "pose source 'udp://127.0.0.1': expected udp://HOST:PORT"),
        ("udp://:5005", "pose source 'udp://:5005': expected udp://HOST:PORT"),
        ("udp://h:0", "pose source 'udp://h:0': expected udp://HOST:PORT"),
        ("udp://h:70000", "pose source 'udp://h:70000': expected udp://HOST:PORT"),
        ("mocap://h", "pose source 'mocap://h': expected mocap:TYPE://HOST"),
        ("mocap:vicon:h", "pose source 'mocap:vicon:h': expected mocap:TYPE://HOST"),
        (
            "mocap:nosuch://10.0.0.1",
            "pose source 'mocap:nosuch://10.0.0.1': mocap type 'nosuch' is not one of "
            "vicon, optitrack, optitrack_closed_source, qualisys, vrpn, motionanalysis, nokov, fzmotion, mock",
        ),
    ],
)
def test_bad_pose_texts_keep_their_messages(text, message):
    with pytest.raises(InputError) as exc:
        parse_pose_spec(text)
    assert str(exc.value) == message
    with pytest.raises(ValueError) as exc:
        FlyConfig(pose=text)
    (err,) = exc.value.errors()
    assert err["loc"] == ("pose",) and err["msg"] == f"Value error, {message}"


@pytest.mark.parametrize(
    "typed, where",
    [
        ({"kind": "udp", "host": "127.0.0.1", "port": 0}, "udp.port"),
        ({"kind": "udp", "port": 5005}, "udp.host"),
        ({"kind": "mocap", "system": "nosuch"}, "mocap.system"),
        ({"kind": "serial"}, "does not match any of the expected tags: 'mavlink', 'udp', 'mocap'"),
        ({"kind": "mavlink", "port": 1}, "mavlink.port"),  # extra keys are refused
    ],
)
def test_bad_typed_pose_is_refused_by_field(typed, where):
    with pytest.raises(InputError, match=where):
        parse_pose_spec(typed)


def test_a_mission_file_reports_the_pose_problem_at_its_line(tmp_path):
    from gameflight.config.mission import load_mission
    from gameflight.errors import MissionError

    root = Path(__file__).resolve().parents[1]
    text = (root / "missions" / "viviani.yaml").read_text().replace("../configs/", str(root / "configs") + "/")
    assert "\nfly:" not in text
    line = text.count("\n") + 2
    bad = tmp_path / "bad.yaml"
    bad.write_text(text + 'fly:\n  pose: "udp://127.0.0.1"\n')
    with pytest.raises(MissionError) as exc:
        load_mission(bad)
    assert str(exc.value) == (
        f"{bad}:{line}: fly.pose: Value error, pose source 'udp://127.0.0.1': expected udp://HOST:PORT (got 'udp://127.0.0.1')"
    )
    good = tmp_path / "typed.yaml"
    good.write_text(text + "fly:\n  pose:\n    kind: udp\n    host: 0.0.0.0\n    port: 5005\n")
    assert load_mission(good).fly.pose == UdpPoseSpec(host="0.0.0.0", port=5005)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_each_spec_builds_its_source_with_the_sections_settings():
    limits = {"pose_max_speed_m_s": 7.0, "pose_jump_slack_m": 0.25, "pose_max_clock_lead_s": 0.2}
    vf = {"window": 5, "polyorder": 1}
    mav = FlyConfig(pose="mavlink", mavlink_pose="odometry", **limits).build_pose_source()
    try:
        assert isinstance(mav, MavlinkPoseSource) and mav.mode == "odometry" and mav.feeds_on_link
        assert (mav.gate.max_speed_m_s, mav.gate.slack_m, mav.gate.max_clock_lead_s) == (7.0, 0.25, 0.2)
        assert mav.message_types() == ("ODOMETRY",)
    finally:
        mav.close()
    port = _free_udp_port()
    udp = FlyConfig(pose=f"udp://127.0.0.1:{port}", velocity_filter=vf, **limits).build_pose_source()
    try:
        assert isinstance(udp, UdpPoseSource) and not udp.feeds_on_link
        assert udp.address == ("127.0.0.1", port) and udp.name == f"udp://127.0.0.1:{port}"
        assert udp.gate.max_speed_m_s == 7.0 and (udp._filter.window, udp._filter.polyorder) == (5, 1)
    finally:
        udp.close()
    mock = "mocap:mock://?rigid_bodies=cf1(1,2,-0.5,1,0,0,0)&frequency=200"
    mocap = FlyConfig(pose=mock, rigid_body="cf1", mocap_frame="ned", velocity_filter=vf).build_pose_source()
    try:
        assert isinstance(mocap, MocapPoseSource) and not mocap.feeds_on_link
        assert (mocap.kind, mocap.rigid_body, mocap.frame) == ("mock", "cf1", "ned")
        assert (mocap._filter.window, mocap._filter.polyorder) == (5, 1)
    finally:
        mocap.close()
    # the body named in the spec wins over fly.rigid_body
    spec = MocapPoseSpec(system="mock", options={"rigid_bodies": "cf2(0,0,0,1,0,0,0)"}, rigid_body="cf2")
    src = spec.build(rigid_body="cf1")
    try:
        assert src.rigid_body == "cf2"
    finally:
        src.close()
    assert MavlinkPoseSpec().build().gate is None  # no section, no gate (as before)
    # a spec says, before its source is opened, what the source will say
    assert [spec.feeds_on_link for spec in (MavlinkPoseSpec, UdpPoseSpec, MocapPoseSpec)] == [True, False, False]


def test_a_port_in_use_is_a_link_error():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        with pytest.raises(LinkError, match="cannot listen for poses"):
            UdpPoseSpec(host="127.0.0.1", port=s.getsockname()[1]).build()
