"""`gameflight sitl MISSION --mavlink URL` as a real process, talked to with pymavlink over loopback UDP.

Each test starts its own vehicle (``udpout`` to a port the test bound first,
so parallel runs never collide), and always ends it in a ``finally``.
Timing tolerances are wide enough for a loaded 2-core machine; the numbers
themselves (50 Hz, 100 Hz, COM_OF_LOSS_T = 1 s, the hover throttle 0.35 of
quad_690g) come from PX4's defaults and the vehicle file.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from gameflight import frames
from gameflight.core.quat import quat_to_rot
from gameflight.link import px4
from gameflight.link.connection import MavConnection, signing_key_from_passphrase

pytestmark = [pytest.mark.realtime, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
G = 9.80665


@contextmanager
def vehicle(*extra: str, duration: float = 60.0, peer_kwargs: dict | None = None):
    """A peer bound on a free loopback port and a vehicle process sending to it."""
    peer = MavConnection("udpin:127.0.0.1:0", **(peer_kwargs or {}))
    port = peer.local_port
    cmd = [
        sys.executable,
        "-m",
        "gameflight.cli",
        "sitl",
        "missions/viviani.yaml",
        "--mavlink",
        f"udpout:127.0.0.1:{port}",
        "--duration",
        str(duration),
        *extra,
    ]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**os.environ, "COLUMNS": "200"}
    )
    try:
        yield peer, proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        peer.close()


def _wait_heartbeat(peer, timeout=30.0):
    return peer.wait_heartbeat(timeout)


class Streamer:
    """Streams SET_ATTITUDE_TARGET at 50 Hz from one thread while collecting telemetry."""

    def __init__(self, peer):
        self.peer = peer
        self.last = {}
        self.heartbeats = []  # (arrival, msg)
        self.last_sp_sent = None

    def _take(self, msg):
        mtype = msg.get_type()
        self.last[mtype] = msg
        if mtype == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.heartbeats.append((time.monotonic(), msg))

    def pump(self, duration, thrust=None, rates_frd=(0.0, 0.0, 0.0), until=None):
        """Run for ``duration`` s (or until ``until(msg)`` is true); returns the matching message or None."""
        end = time.monotonic() + duration
        next_sp = time.monotonic()
        while time.monotonic() < end:
            now = time.monotonic()
            if thrust is not None and now >= next_sp:
                self.peer.mav.set_attitude_target_send(
                    0, 1, 1, px4.TYPE_MASK_BODY_RATES_THRUST, [0, 0, 0, 0], *rates_frd, thrust
                )
                self.last_sp_sent = now
                next_sp += 0.02
            wait = max(0.0, min(end, next_sp if thrust is not None else end) - time.monotonic())
            msg = self.peer.recv(min(wait, 0.02))
            if msg is not None:
                self._take(msg)
                if until is not None and until(msg):
                    return msg
        return None

    def command(self, cmd, *params, thrust=None, timeout=3.0):
        self.peer.command_long_send(1, 1, cmd, *params)
        ack = self.pump(timeout, thrust=thrust, until=lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd)
        assert ack is not None, f"no COMMAND_ACK for {cmd}"
        return ack.result


def _rate(peer, mtype, window):
    """Messages of a type per second over a window, from arrival times."""
    times = []
    end = time.monotonic() + window
    while time.monotonic() < end:
        m = peer.recv(0.05)
        if m is not None and m.get_type() == mtype:
            times.append(time.monotonic())
    return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 2 else 0.0


def test_heartbeat_rates_and_acks():
    with vehicle() as (peer, proc):
        hb = _wait_heartbeat(peer)
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert (hb.type, hb.autopilot) == (px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4)
        assert hb.base_mode == px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert px4.Px4Mode.from_custom_mode(hb.custom_mode) == px4.HOLD
        from gameflight.link.connection import mavlink_module

        assert mavlink_module().interpret_px4_mode(hb.base_mode, hb.custom_mode) == "LOITER"  # pymavlink's decoder
        assert hb.system_status == px4.MAV_STATE_STANDBY
        assert peer.mavlink.WIRE_PROTOCOL_VERSION == "2.0"

        # default rates (PX4's offboard link streams these at 50 Hz)
        counts, first, last, boot_ms = {}, {}, {}, []
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:
            m = peer.recv(0.05)
            if m is None:
                continue
            k = m.get_type()
            now = time.monotonic()
            counts[k] = counts.get(k, 0) + 1
            first.setdefault(k, now)
            last[k] = now
            if k == "ATTITUDE_QUATERNION":
                boot_ms.append((now, m.time_boot_ms))
        for k in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY"):
            rate = (counts[k] - 1) / (last[k] - first[k])
            assert 45.0 < rate < 55.0, (k, rate)
        assert counts["HEARTBEAT"] in (2, 3, 4)
        assert counts.get("EXTENDED_SYS_STATE", 0) >= 2
        # time_boot_ms runs with the wall clock (20 ms slack for scheduling)
        (t0, ms0), (t1, ms1) = boot_ms[0], boot_ms[-1]
        assert abs((ms1 - ms0) / 1000.0 - (t1 - t0)) < 0.02

        assert (
            peer.command_long(1, 1, px4.MAV_CMD_SET_MESSAGE_INTERVAL, px4.MSG_ID_ATTITUDE_QUATERNION, 10_000)
            == px4.MAV_RESULT_ACCEPTED
        )
        rate = _rate(peer, "ATTITUDE_QUATERNION", 2.0)
        assert 90.0 < rate < 110.0, rate
        assert peer.command_long(1, 1, 31337) == px4.MAV_RESULT_UNSUPPORTED
        assert (
            peer.command_long(1, 1, px4.MAV_CMD_DO_SET_MODE, 1, px4.MainMode.OFFBOARD, 0)
            == px4.MAV_RESULT_TEMPORARILY_REJECTED
        )

        peer.mav.param_request_read_send(1, 1, b"MPC_THR_HOVER", -1)
        pv = peer.recv_match("PARAM_VALUE", timeout=3.0)
        assert pv is not None and pv.param_id == "MPC_THR_HOVER" and pv.param_value == pytest.approx(0.35)
        peer.command_long_send(1, 1, px4.MAV_CMD_REQUEST_MESSAGE, px4.MSG_ID_AUTOPILOT_VERSION)
        assert peer.recv_match("AUTOPILOT_VERSION", timeout=3.0) is not None

        proc.send_signal(signal.SIGINT)  # a clean exit on Ctrl-C
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == 0, out
        assert "stopped (signal)" in out


def test_offboard_stream_climb_roll_and_loss_to_hold():
    with vehicle() as (peer, proc):
        _wait_heartbeat(peer)
        s = Streamer(peer)
        # heartbeats at 20 Hz so mode changes are seen within 50 ms
        assert s.command(px4.MAV_CMD_SET_MESSAGE_INTERVAL, px4.MSG_ID_HEARTBEAT, 50_000) == px4.MAV_RESULT_ACCEPTED
        assert s.command(px4.MAV_CMD_DO_SET_MODE, 1, px4.MainMode.OFFBOARD, 0) == px4.MAV_RESULT_TEMPORARILY_REJECTED

        s.pump(0.5, thrust=0.3)  # below hover (0.35): the stream is alive, nothing lifts
        assert s.command(px4.MAV_CMD_DO_SET_MODE, 1, px4.MainMode.OFFBOARD, 0, thrust=0.3) == px4.MAV_RESULT_ACCEPTED
        assert s.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1, thrust=0.3) == px4.MAV_RESULT_ACCEPTED
        s.pump(0.3, thrust=0.3)
        hb = s.heartbeats[-1][1]
        assert px4.is_offboard(hb.custom_mode) and px4.is_armed(hb.base_mode)
        assert s.last["LOCAL_POSITION_NED"].z == 0.0  # armed, below hover: still on the ground

        # thrust above hover climbs: a = (0.5 / 0.35 - 1) g = 4.2 m/s^2
        s.pump(1.5, thrust=0.5)
        lp = s.last["LOCAL_POSITION_NED"]
        a = (0.5 / 0.35 - 1.0) * G
        assert 0.5 * a * 1.2**2 < -lp.z < 0.5 * a * 1.6**2, lp  # 1.5 s of climb, give or take scheduling
        assert a * 1.2 < -lp.vz < a * 1.6
        assert abs(lp.x) < 1e-6 and abs(lp.y) < 1e-6

        # a positive FRD roll rate rolls right wing down and drifts to the right
        aq = s.last["ATTITUDE_QUATERNION"]
        q0 = np.array([aq.q1, aq.q2, aq.q3, aq.q4])
        right0 = quat_to_rot(q0)[:, 1]  # FRD +y in NED
        p0 = np.array([lp.x, lp.y, lp.z])
        s.pump(0.5, thrust=0.5, rates_frd=(0.4, 0.0, 0.0))
        aq = s.last["ATTITUDE_QUATERNION"]
        roll = frames.euler_ned_frd([aq.q1, aq.q2, aq.q3, aq.q4])[0]
        assert 0.4 * 0.35 < roll < 0.4 * 0.65, roll
        assert aq.rollspeed == pytest.approx(0.4, abs=1e-6)
        s.pump(0.5, thrust=0.5)
        lp = s.last["LOCAL_POSITION_NED"]
        assert (np.array([lp.x, lp.y, lp.z]) - p0) @ right0 > 0.05

        # the stream stops: Hold after COM_OF_LOSS_T = 1 s
        t_stop = s.last_sp_sent
        hold = s.pump(3.0, until=lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == px4.HOLD.custom_mode)
        assert hold is not None, "no Hold after the stream stopped"
        elapsed = s.heartbeats[-1][0] - t_stop
        assert 0.95 < elapsed < 1.3, elapsed  # COM_OF_LOSS_T + a 20 Hz heartbeat + scheduling
        assert px4.is_armed(hold.base_mode)


def test_signed_link_drops_unsigned_input():
    key = "gameflight test key"
    with vehicle("--signing-key", key, peer_kwargs={}) as (peer, proc):
        hb = _wait_heartbeat(peer)  # our peer has no key yet: signed messages still parse
        assert hb.get_msgbuf()[2] & 0x01  # incompat_flags: MAVLINK_IFLAG_SIGNED
        peer.command_long_send(1, 1, 31337)
        # unsigned: ignored (an ACK would have parsed here: this peer has no key, so it accepts signed input)
        assert peer.recv_match("COMMAND_ACK", timeout=1.0) is None
        peer.setup_signing(signing_key_from_passphrase(key))
        assert peer.command_long(1, 1, 31337) == px4.MAV_RESULT_UNSUPPORTED
        hb = _wait_heartbeat(peer)
        assert hb.get_signed()  # and its signature checks out with the key
        proc.send_signal(signal.SIGTERM)  # a clean exit on SIGTERM too
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == 0 and "stopped (signal)" in out, out


@pytest.mark.parametrize(
    "args, code, text",
    [
        (["--mavlink", "udpout:127.0.0.1:9", "--hover-throttle", "1.5"], 2, "--true-hover-throttle"),
        (["--mavlink", "flight.tlog"], 3, "unsupported connection URL"),
    ],
)
def test_bad_options_exit_with_a_clear_error(args, code, text):
    res = subprocess.run(
        [sys.executable, "-m", "gameflight.cli", "sitl", "missions/viviani.yaml", *args, "--duration", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "COLUMNS": "200"},
    )
    assert res.returncode == code
    assert text in res.stderr and "Traceback" not in res.stderr + res.stdout
    assert "true_hover_throttle" not in res.stderr  # the option's name, never the internal field's (issue 14)
