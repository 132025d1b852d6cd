"""`gameflight sitl MISSION --mavlink URL --autopilot ardupilot` as a real process, seen by peers other than `fly`.

pymavlink decodes the vehicle as ArduCopter by itself (``mavutil.mode_string_v10``
reads ArduCopter's mode table for MAV_AUTOPILOT_ARDUPILOTMEGA), and MAVSDK's
discovery names its autopilot type ArduPilot. Modes, parameters and ACKs are
ArduCopter's (issue 13).
"""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from gameflight.link import px4
from gameflight.link.connection import MavConnection

pytestmark = [pytest.mark.realtime, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]


@contextmanager
def arducopter(port: int, duration: float = 60.0):
    cmd = [sys.executable, "-m", "gameflight.cli", "sitl", "missions/viviani.yaml", "--mavlink"]
    cmd += [f"udpout:127.0.0.1:{port}", "--duration", str(duration), "--autopilot", "ardupilot"]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**os.environ, "COLUMNS": "200"}
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)


def _heartbeat(peer, timeout=10.0):
    while True:
        hb = peer.recv_match("HEARTBEAT", timeout=timeout)
        assert hb is not None, "no heartbeat"
        if hb.get_srcComponent() == 1:
            return hb


def _param(peer, name: str, value=None):
    if value is None:
        peer.mav.param_request_read_send(1, 1, name.encode(), -1)
    else:
        peer.mav.param_set_send(1, 1, name.encode(), float(value), px4.MAV_PARAM_TYPE_INT32)
    msg = peer.recv_match("PARAM_VALUE", timeout=5.0, condition=lambda m: m.param_id == name)
    assert msg is not None, name
    return msg


def _count(peer, mtype: str, window_s: float) -> int:
    n, end = 0, time.monotonic() + window_s
    while (left := end - time.monotonic()) > 0:
        if peer.recv_match(mtype, timeout=left) is not None:
            n += 1
    return n


def test_pymavlink_sees_an_arducopter_its_modes_params_and_acks():
    from pymavlink import mavutil

    peer = MavConnection("udpin:127.0.0.1:0")
    with arducopter(peer.local_port) as proc:
        hb = _heartbeat(peer, 30.0)
        assert hb.autopilot == px4.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == px4.MAV_TYPE_QUADROTOR
        assert hb.custom_mode == 5 and mavutil.mode_string_v10(hb) == "LOITER"
        g = _param(peer, "GUID_OPTIONS")
        assert g.param_value == 0.0 and g.param_type == px4.MAV_PARAM_TYPE_INT32  # ArduPilot's default, a plain number
        assert _param(peer, "GUID_TIMEOUT").param_value == pytest.approx(3.0)
        assert _param(peer, "MOT_THST_HOVER").param_value == pytest.approx(0.35, abs=1e-6)  # quad_690g
        assert _param(peer, "GUID_OPTIONS", 8).param_value == 8.0
        assert _param(peer, "GUID_OPTIONS").param_value == 8.0
        names = {}
        for number, want_result in ((4, 0), (17, 0), (6, px4.MAV_RESULT_DENIED), (9, 0)):
            result = peer.command_long(1, 1, px4.MAV_CMD_DO_SET_MODE, 1.0, float(number), timeout=3.0)
            assert result == want_result, (number, result)
            if want_result == 0:
                for _ in range(5):  # the next heartbeats say the new mode
                    hb = _heartbeat(peer)
                    if hb.custom_mode == number:
                        break
                names[number] = mavutil.mode_string_v10(hb)
        assert names == {4: "GUIDED", 17: "BRAKE", 9: "LAND"}
        # REQUEST_DATA_STREAM: POSITION (6) at 5 Hz, then every stream stopped
        peer.mav.request_data_stream_send(1, 1, 6, 5, 1)
        assert 6 <= _count(peer, "LOCAL_POSITION_NED", 2.0) <= 14
        peer.mav.request_data_stream_send(1, 1, 0, 0, 0)
        _count(peer, "LOCAL_POSITION_NED", 0.3)  # (what was on the way)
        assert _count(peer, "LOCAL_POSITION_NED", 1.0) == 0 and _count(peer, "ATTITUDE", 0.2) == 0
    out = proc.stdout.read()
    assert "simulated ArduPilot vehicle" in out and "mode LOITER -> GUIDED" in out, out
    peer.close()


async def _mavsdk_view(port: int) -> dict:
    from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as md:
        await md.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await md.first_autopilot(timeout_s=30.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel = TelemetryAsync(system)
        from mavsdk.asyncio.plugins.telemetry import FlightMode

        mode = None
        for _ in range(40):  # the flight mode comes with the next 1 Hz heartbeat
            mode = await tel.flight_mode()
            if mode != FlightMode.UNKNOWN:
                break
            await asyncio.sleep(0.05)
        return {
            "autopilot": await system.autopilot_type(),
            "ArduPilot": Autopilot.ARDUPILOT,
            "mode": mode,
            "HOLD": FlightMode.HOLD,
        }


def test_mavsdk_sees_the_simulated_vehicle_as_ardupilot():
    pytest.importorskip("mavsdk")
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with arducopter(port):
        seen = asyncio.run(asyncio.wait_for(_mavsdk_view(port), timeout=60.0))
    print(f"\nMAVSDK: autopilot {seen['autopilot']}, flight mode {seen['mode']}")
    assert seen["autopilot"] == seen["ArduPilot"]
    assert seen["mode"] == seen["HOLD"]  # MAVSDK's name for ArduCopter's LOITER
