"""MAVLink 2 signing as the spec says (issue 11, item 3), and peer locking on udpin.

gameflight.link.signing verifies the signature *before* any timestamp is
stored. pymavlink 2.4.50's own ``check_signature`` stores the stream timestamp
first, so one forged frame with the largest timestamp locks out every later
genuine frame: the tests show that lock-out with pymavlink's checker and its
absence with gameflight's, on real UDP sockets on 127.0.0.1. pymavlink's
*signing* is the reference the signatures are cross-checked against.
"""

from __future__ import annotations

import socket
import struct
import time

import pytest

from gameflight.errors import LinkError
from gameflight.link import px4
from gameflight.link.connection import MavConnection, mavlink_module
from gameflight.link.signing import (
    MAX_TIMESTAMP,
    NEW_STREAM_WINDOW_TICKS,
    SignatureVerifier,
    Verdict,
    resign,
    signature_48,
    signature_block,
    timestamp_now,
)

#: real processes, real sockets or wall-clock bounds: the xdist group "realtime" (tests/conftest.py)
pytestmark = pytest.mark.realtime

KEY = bytes(range(7, 39))
OTHER_KEY = bytes(32)


def _signer(key: bytes | None = KEY, sysid: int = 1, compid: int = 1, link_id: int = 0, timestamp: int | None = None):
    """A pymavlink MAVLink object that signs (pymavlink signs correctly) and packs without a file."""
    ml = mavlink_module().mavlink
    mav = ml.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id
        mav.signing.timestamp = timestamp_now() if timestamp is None else timestamp
        mav.signing.sign_outgoing = True
    return mav


def _heartbeat(mav, autopilot: int = px4.MAV_AUTOPILOT_PX4) -> bytes:
    return bytes(mav.heartbeat_encode(px4.MAV_TYPE_QUADROTOR, autopilot, 1, 0, px4.MAV_STATE_STANDBY).pack(mav))


def _forge_max_timestamp(genuine: bytes) -> bytes:
    """The attacker's frame: a genuine frame's header and payload with timestamp 2^48-1 and a made-up signature."""
    block = signature_block(genuine)
    return genuine[:-13] + struct.pack("<BQ", block.link_id, MAX_TIMESTAMP)[:7] + b"\x5a" * 6


def _recv_all(conn: MavConnection, want: int, seconds: float = 1.5) -> list:
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end and len(out) < want:
        m = conn.recv(0.05)
        if m is not None:
            out.append(m)
    return out


# ----------------------------------------------------------------------------- the algorithm
def test_signature_matches_pymavlink_signing():
    """sha256_48(key + header + payload + CRC + link id + timestamp) is what pymavlink's sign_packet appends."""
    mav = _signer(link_id=3, timestamp=123_456_789)
    frame = _heartbeat(mav)
    assert frame[0] == 0xFD and frame[2] & 0x01
    block = signature_block(frame)
    assert (block.link_id, block.timestamp) == (3, 123_456_789)
    assert signature_48(KEY, frame[:-6]) == frame[-6:] == block.signature
    assert resign(KEY, frame, link_id=3, timestamp=123_456_789) == frame
    # and pymavlink's parser, with the same key, accepts what gameflight signs
    other = resign(KEY, frame, link_id=3, timestamp=123_456_790)
    rx = _signer(key=KEY, timestamp=0)
    msg = rx.decode(bytearray(other))
    assert msg.get_type() == "HEARTBEAT" and msg.get_signed()
    assert signature_48(OTHER_KEY, frame[:-6]) != frame[-6:]


def test_verifier_compares_the_signature_before_any_timestamp_is_stored():
    mav = _signer()
    v = SignatureVerifier(KEY)
    clock0 = v.clock.timestamp
    genuine = [_heartbeat(mav) for _ in range(5)]
    assert v.check(_forge_max_timestamp(genuine[0])) is Verdict.BAD_SIGNATURE
    assert v.streams == {} and v.clock.timestamp == clock0  # the forged frame changed nothing
    assert [v.check(f) for f in genuine] == [Verdict.ACCEPTED] * 5
    assert v.check(genuine[4]) is Verdict.REPLAYED  # same timestamp again
    assert v.check(genuine[2]) is Verdict.REPLAYED  # an older one
    assert v.streams[(1, 1, 0)] == signature_block(genuine[4]).timestamp
    assert v.counts == {"BAD_SIGNATURE": 1, "ACCEPTED": 5, "REPLAYED": 2}


def test_pymavlinks_own_checker_is_locked_out_by_one_forged_frame():
    """The point of the module: pymavlink's check_signature stores 2^48-1 before comparing, then refuses everything."""
    mav = _signer()
    genuine = [_heartbeat(mav) for _ in range(3)]
    rx = _signer(key=KEY)
    ml = mavlink_module().mavlink
    with pytest.raises(ml.MAVError):
        rx.decode(bytearray(_forge_max_timestamp(genuine[0])))
    for f in genuine:
        with pytest.raises(ml.MAVError):
            rx.decode(bytearray(f))
    assert rx.signing.stream_timestamps[(0, 1, 1)] == MAX_TIMESTAMP


def test_new_stream_more_than_a_minute_behind_is_refused_and_the_clock_follows_accepted_frames():
    now = timestamp_now()
    v = SignatureVerifier(KEY, initial_timestamp=now, wall_clock=lambda: now)  # the wall clock held: an exact edge
    old = _heartbeat(_signer(sysid=2, timestamp=now - NEW_STREAM_WINDOW_TICKS - 1))
    assert v.check(old) is Verdict.STALE_STREAM and (2, 1, 0) not in v.streams
    edge = _heartbeat(_signer(sysid=3, timestamp=now - NEW_STREAM_WINDOW_TICKS))
    assert v.check(edge) is Verdict.ACCEPTED
    ahead = _heartbeat(_signer(sysid=4, timestamp=now + 1000))
    assert v.check(ahead) is Verdict.ACCEPTED and v.clock.timestamp == now + 1000
    # streams are per (sysid, compid, link id): link 1 of system 3 is a new stream
    assert v.check(_heartbeat(_signer(sysid=3, link_id=1, timestamp=now))) is Verdict.ACCEPTED


def test_unsigned_and_too_many_streams():
    ml = mavlink_module().mavlink
    v = SignatureVerifier(KEY, accept_unsigned=[ml.MAVLINK_MSG_ID_RADIO_STATUS], max_streams=2)
    plain = _signer(key=None)
    assert v.check(_heartbeat(plain)) is Verdict.UNSIGNED
    radio = bytes(plain.radio_status_encode(1, 2, 3, 4, 5, 6, 7).pack(plain))
    assert v.check(radio) is Verdict.ACCEPTED_UNSIGNED
    assert v.check(b"\xfd\x09") is Verdict.MALFORMED
    assert v.check(_heartbeat(_signer(sysid=1))) is Verdict.ACCEPTED
    assert v.check(_heartbeat(_signer(sysid=2))) is Verdict.ACCEPTED
    assert v.check(_heartbeat(_signer(sysid=3))) is Verdict.TOO_MANY_STREAMS
    assert v.rejected() == 3


# ----------------------------------------------------------------------------- real UDP sockets
def test_forged_max_timestamp_over_udp_pymavlink_locks_out_gameflight_does_not():
    mav = _signer()
    genuine = [_heartbeat(mav) for _ in range(20)]
    forged = _forge_max_timestamp(genuine[0])
    mavutil = mavlink_module()

    # pymavlink alone (its mavutil udpin with its own checker): no genuine frame gets through after the forgery
    raw = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255)
    raw.setup_signing(KEY, sign_outgoing=True, link_id=0)
    port = raw.port.getsockname()[1]
    ours = MavConnection("udpin:127.0.0.1:0", signing_key=KEY)
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for dest in (("127.0.0.1", port), ("127.0.0.1", ours.local_port)):
                s.sendto(forged, dest)
                for f in genuine:
                    s.sendto(f, dest)
                s.sendto(genuine[-1], dest)  # a replay of the last genuine frame
        heard = 0
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            try:
                m = raw.recv_msg()
            except Exception:
                continue
            if m is None:
                time.sleep(0.01)
            elif m.get_type() == "HEARTBEAT":
                heard += 1
        assert heard == 0  # pymavlink: every genuine frame refused as "old"
        assert raw.mav.signing.stream_timestamps[(0, 1, 1)] == MAX_TIMESTAMP

        got = _recv_all(ours, 21)
        assert [m.get_type() for m in got] == ["HEARTBEAT"] * 20  # every genuine frame, the replay not
        assert all(m.get_signed() for m in got)
        assert ours.stats.signing["BAD_SIGNATURE"] == 1 and ours.stats.signing["REPLAYED"] == 1
        assert ours.stats.signing["ACCEPTED"] == 20 and ours.stats.bad == 2
        assert ours.verifier.streams[(1, 1, 0)] == signature_block(genuine[-1]).timestamp
    finally:
        raw.close()
        ours.close()


def test_unsigned_frames_on_a_signed_link_are_dropped_and_counted_over_udp():
    ml = mavlink_module().mavlink
    conn = MavConnection("udpin:127.0.0.1:0", signing_key=KEY, accept_unsigned_ids=[ml.MAVLINK_MSG_ID_RADIO_STATUS])
    plain, signed = _signer(key=None), _signer()
    wrong = _signer(key=OTHER_KEY)
    radio = bytes(plain.radio_status_encode(1, 2, 3, 4, 5, 6, 7).pack(plain))
    bad_radio = bytes(wrong.radio_status_encode(1, 2, 3, 4, 5, 6, 7).pack(wrong))
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for frame in (
                _heartbeat(plain),
                _heartbeat(plain),
                radio,
                bad_radio,
                _heartbeat(wrong),
                _heartbeat(signed),
            ):
                s.sendto(frame, ("127.0.0.1", conn.local_port))
        got = _recv_all(conn, 3)
        assert [(m.get_type(), m.get_signed()) for m in got] == [("RADIO_STATUS", False), ("HEARTBEAT", True)]
        assert conn.stats.unsigned_dropped == 2  # the unsigned heartbeats
        assert conn.stats.signing["ACCEPTED_UNSIGNED"] == 1  # RADIO_STATUS, on purpose
        assert conn.stats.signing["BAD_SIGNATURE"] == 2  # a wrongly signed RADIO_STATUS is not "unsigned"
    finally:
        conn.close()


# ----------------------------------------------------------------------------- peer locking
def _udp(timeout: float = 0.3) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(timeout)
    return s


def _received(s: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(s.recv(65535))
        except (TimeoutError, BlockingIOError):
            return out


def test_unlocked_udpin_sends_everything_to_a_stranger():
    """Why locking exists: pymavlink's udpin makes one datagram's sender a peer forever."""
    conn = MavConnection("udpin:127.0.0.1:0", signing_key=KEY)
    stranger = _udp()
    try:
        stranger.sendto(b"hello", ("127.0.0.1", conn.local_port))
        assert conn.recv(0.3) is None  # not MAVLink, but its sender is now a peer
        conn.send_heartbeat()
        got = _received(stranger)
        assert len(got) == 1 and got[0][2] & 0x01  # a signed frame, to a stranger
    finally:
        conn.close()
        stranger.close()


@pytest.mark.parametrize("signed", [True, False])
def test_locked_udpin_talks_only_to_the_autopilot(signed):
    key = KEY if signed else None
    conn = MavConnection("udpin:127.0.0.1:0", signing_key=key, lock_peer=True, source_system=255, source_component=191)
    stranger, vehicle = _udp(), _udp()
    dest = ("127.0.0.1", conn.local_port)
    vmav = _signer(key=key)
    try:
        # before the lock: a stranger's datagram, a GCS heartbeat (autopilot INVALID), a component-2 heartbeat
        stranger.sendto(b"hello", dest)
        stranger.sendto(_heartbeat(_signer(key=key, sysid=42, compid=1), autopilot=px4.MAV_AUTOPILOT_INVALID), dest)
        stranger.sendto(_heartbeat(_signer(key=key, sysid=42, compid=2)), dest)
        if signed:  # an unsigned autopilot heartbeat does not lock a signed link (issue 11: "system 42")
            stranger.sendto(_heartbeat(_signer(key=None, sysid=42)), dest)
        msgs = _recv_all(conn, 10, seconds=0.5)
        assert conn.peer is None
        assert all(m.get_srcSystem() == 42 for m in msgs)
        conn.send_heartbeat()  # nothing goes out before the lock: there is nobody to send it to
        assert conn.stats.held == 1 and conn.stats.sent == 0
        assert _received(stranger) == []

        vehicle.sendto(_heartbeat(vmav), dest)
        hb = conn.wait_heartbeat(2.0)
        assert hb.get_srcSystem() == 1 and conn.peer == vehicle.getsockname()
        assert hb.get_signed() is signed

        conn.send_heartbeat()
        assert len(_received(vehicle)) == 1 and conn.stats.sent == 1
        # after the lock: the stranger's datagrams are dropped unparsed, even a copy of the vehicle's own frame
        before = conn.stats.foreign
        stranger.sendto(b"hello", dest)
        stranger.sendto(_heartbeat(vmav), dest)
        vehicle.sendto(_heartbeat(vmav), dest)
        got = _recv_all(conn, 2, seconds=0.6)
        assert [m.get_srcSystem() for m in got] == [1]
        assert conn.stats.foreign == before + 2
        conn.send_heartbeat()
        assert _received(stranger) == []
        assert len(_received(vehicle)) == 1
    finally:
        conn.close()
        stranger.close()
        vehicle.close()


def test_lock_peer_needs_udpin():
    with pytest.raises(LinkError, match="udpin"):
        MavConnection("udpout:127.0.0.1:9", lock_peer=True)


def test_tlog_holds_no_signatures(tmp_path):
    """The spec's "Logging": signed frames go to the tlog with the flag cleared and the block removed (CRC redone)."""
    log = tmp_path / "link.tlog"
    conn = MavConnection("udpin:127.0.0.1:0", signing_key=KEY, tlog=log)
    vehicle = _udp()
    try:
        vehicle.sendto(_heartbeat(_signer()), ("127.0.0.1", conn.local_port))
        assert conn.wait_heartbeat(2.0).get_signed()
        conn.send_heartbeat()
        conn.mav.set_attitude_target_send(0, 1, 1, px4.TYPE_MASK_BODY_RATES_THRUST, [1, 0, 0, 0], 0.1, -0.2, 0.3, 0.5)
    finally:
        conn.close()
        vehicle.close()
    data = log.read_bytes()
    frames, pos = [], 0
    while pos < len(data):
        pos += 8  # the time stamp
        n = 10 + data[pos + 1] + 2
        frames.append(data[pos : pos + n])
        pos += n
    assert pos == len(data) and len(frames) == 3
    rx = _signer(key=None)
    msgs = [rx.decode(bytearray(f)) for f in frames]  # strict CRC check, no key: each frame is a valid unsigned frame
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "HEARTBEAT", "SET_ATTITUDE_TARGET"]
    assert all(not f[2] & 0x01 for f in frames)
    assert msgs[2].body_pitch_rate == pytest.approx(-0.2) and msgs[0].autopilot == px4.MAV_AUTOPILOT_PX4


# ----------------------------------------------------------------------------- a real vehicle process
@pytest.mark.slow
def test_forged_frame_does_not_lock_fly_out_of_a_real_signed_vehicle(tmp_path):
    """Issue 11 item 3 with real processes: a stranger sends the vehicle ONE frame in fly's stream
    (255, 191, link 0) with timestamp 2^48-1 and a wrong signature; fly's signed commands still get ACKs.
    With pymavlink's checker the vehicle dropped every later frame of fly (it went to Hold)."""
    import os
    import subprocess
    import sys

    from conftest import ROOT

    key_file = tmp_path / "key"
    key_file.write_bytes(KEY)
    fly = MavConnection("udpin:127.0.0.1:0", signing_key=KEY, lock_peer=True, source_system=255, source_component=191)
    cmd = [
        sys.executable,
        "-m",
        "gameflight.cli",
        "sitl",
        "missions/viviani.yaml",
        "--mavlink",
        f"udpout:127.0.0.1:{fly.local_port}",
        "--duration",
        "30",
        "--signing-key",
        str(key_file),
    ]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={**os.environ, "COLUMNS": "250"}
    )
    stranger = _udp()
    try:
        fly.wait_heartbeat(30.0)
        assert fly.peer is not None
        assert fly.command_long(1, 1, px4.MAV_CMD_REQUEST_MESSAGE, 148.0, timeout=1.0) is not None  # the link works
        # the forgery: fly's own stream key, the largest timestamp, a made-up signature
        genuine = _heartbeat(_signer(sysid=255, compid=191, link_id=0))
        stranger.sendto(_forge_max_timestamp(genuine), fly.peer)
        time.sleep(0.3)
        results = [fly.command_long(1, 1, px4.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, timeout=1.0) for _ in range(3)]
        assert len(results) == 3  # every command was answered: no LinkError "no COMMAND_ACK"
        assert _received(stranger) == []  # and fly sent nothing to the stranger
    finally:
        proc.kill()
        proc.wait(timeout=10)
        fly.close()
        stranger.close()
