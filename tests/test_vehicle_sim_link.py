"""The pymavlink adapter (gameflight.link.connection): URLs, MAVLink 2 on the wire, signing, tlog, timeouts."""

from __future__ import annotations

import socket

import pytest

from gameflight.errors import LinkError
from gameflight.link import px4
from gameflight.link.connection import MavConnection, mavlink_module, parse_url, signing_key_from_passphrase

#: real processes, real sockets or wall-clock bounds: the xdist group "realtime" (tests/conftest.py)
pytestmark = pytest.mark.realtime


def test_parse_url_forms():
    assert str(parse_url("udpin:0.0.0.0:14540")) == "udpin:0.0.0.0:14540"
    assert str(parse_url("udpin://0.0.0.0:14540")) == "udpin:0.0.0.0:14540"  # MAVSDK's spelling
    assert str(parse_url("udp:127.0.0.1:14550")) == "udpin:127.0.0.1:14550"
    assert str(parse_url("udpout:localhost:14540")) == "udpout:localhost:14540"
    assert parse_url("tcp:127.0.0.1:5760").scheme == "tcp"
    e = parse_url("/dev/ttyACM0:921600")
    assert (e.scheme, e.device, e.baud) == ("serial", "/dev/ttyACM0", 921600)
    assert parse_url("serial:///dev/ttyUSB0,57600").device == "/dev/ttyUSB0"
    assert parse_url("/dev/ttyUSB1").baud == 57600
    for bad in ["", "flight.tlog", "udpin:127.0.0.1", "udpin:127.0.0.1:99999", "http://x:1", "127.0.0.1:14550"]:
        with pytest.raises(LinkError):
            parse_url(bad)


def test_mavlink2_on_the_wire_and_source_ids():
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    raw.settimeout(2.0)
    try:
        with MavConnection(f"udpout:127.0.0.1:{raw.getsockname()[1]}", source_system=42, source_component=191) as c:
            c.send_heartbeat()
            data, _ = raw.recvfrom(512)
    finally:
        raw.close()
    assert data[0] == 0xFD  # MAVLink 2 magic (v1 would be 0xFE)
    assert (data[5], data[6]) == (42, 191)  # sysid, compid in the v2 header
    assert data[7:10] == bytes([0, 0, 0])  # message id 0 = HEARTBEAT


def test_signing_accepts_signed_and_drops_unsigned():
    key = signing_key_from_passphrase("a key")
    assert len(key) == 32
    with MavConnection("udpin:127.0.0.1:0", signing_key=key) as rx:
        port = rx.local_port
        with (
            MavConnection(f"udpout:127.0.0.1:{port}", signing_key=key) as good,
            MavConnection(f"udpout:127.0.0.1:{port}") as plain,
        ):
            plain.send_heartbeat()
            assert rx.recv(0.5) is None and rx.stats.bad == 1
            good.send_heartbeat()
            m = rx.recv(1.0)
            assert m is not None and m.get_signed()
    with pytest.raises(LinkError):
        MavConnection("udpin:127.0.0.1:0", signing_key=b"short")


def test_tlog_holds_both_directions_and_pymavlink_reads_it(tmp_path):
    path = tmp_path / "flight.tlog"
    with MavConnection("udpin:127.0.0.1:0", source_system=1, source_component=1) as vehicle:
        with MavConnection(f"udpout:127.0.0.1:{vehicle.local_port}", tlog=path) as flyer:
            flyer.send_heartbeat()
            assert vehicle.recv(1.0) is not None
            vehicle.mav.heartbeat_send(px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4, 1, px4.HOLD.custom_mode, 3)
            assert flyer.recv(1.0) is not None
            flyer.mav.set_attitude_target_send(0, 1, 1, 128, [0, 0, 0, 0], 0.1, -0.2, 0.3, 0.5)
    log = mavlink_module().mavlink_connection(str(path))
    seen = []
    stamps = []
    while True:
        m = log.recv_match()
        if m is None:
            break
        seen.append((m.get_type(), m.get_srcSystem()))
        stamps.append(m._timestamp)
    assert seen == [("HEARTBEAT", 255), ("HEARTBEAT", 1), ("SET_ATTITUDE_TARGET", 255)]
    assert stamps == sorted(stamps) and stamps[-1] - stamps[0] < 5.0


def test_timeouts_raise_link_errors():
    with MavConnection("udpin:127.0.0.1:0") as c:
        with pytest.raises(LinkError, match="no autopilot heartbeat"):
            c.wait_heartbeat(0.2)
        with pytest.raises(LinkError, match="no COMMAND_ACK"):
            c.command_long(1, 1, px4.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=0.1, retries=2)


def test_heartbeats_of_ground_stations_are_not_autopilots():
    with MavConnection("udpin:127.0.0.1:0") as c:
        with MavConnection(f"udpout:127.0.0.1:{c.local_port}", source_system=1, source_component=1) as gcs:
            gcs.send_heartbeat()  # MAV_AUTOPILOT_INVALID, as a companion or ground station sends
            with pytest.raises(LinkError):
                c.wait_heartbeat(0.3)
            gcs.mav.heartbeat_send(px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4, 1, 0, 3)
            assert c.wait_heartbeat(1.0).autopilot == px4.MAV_AUTOPILOT_PX4
