"""MAVSDK 4.x (its embedded core, ``mavsdk.asyncio``) as a real peer of the simulated PX4 vehicle.

MAVSDK decides for itself what the vehicle is (autopilot type from the
heartbeat, component 1), how to arm, how to start and stop offboard (it
streams AttitudeRate setpoints at 20 Hz, type_mask 128) and how to read
telemetry; the vehicle must answer as PX4 would, and move physically.
"""

from __future__ import annotations

import asyncio
import math
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gameflight.core.quat import quat_to_rot

pytestmark = [pytest.mark.realtime, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
G = 9.80665


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _scenario(port: int) -> dict:
    from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk, Vehicle
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import AttitudeRate, OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    seen: dict = {}
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as md:
        await md.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await md.first_autopilot(timeout_s=30.0)
        assert system is not None, "MAVSDK found no autopilot"
        assert await system.autopilot_type() == Autopilot.PX4
        assert await system.vehicle_type() == Vehicle.MULTICOPTER
        tel, act, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)

        await act.arm()
        for _ in range(40):  # MAVSDK learns the armed state from the next 1 Hz heartbeat
            if await tel.armed():
                break
            await asyncio.sleep(0.05)
        seen["armed"] = await tel.armed()
        await off.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.5))  # above the 0.35 hover
        await off.start()
        await asyncio.sleep(1.5)
        seen["mode_in_offboard"] = await tel.flight_mode()
        seen["climb"] = await tel.position_velocity_ned()

        q = await tel.attitude_quaternion()
        seen["right0"] = quat_to_rot(np.array([q.w, q.x, q.y, q.z]))[:, 1]  # FRD +y in NED
        p = seen["climb"].position
        seen["p0"] = np.array([p.north_m, p.east_m, p.down_m])
        await off.set_attitude_rate(AttitudeRate(20.0, 0.0, 0.0, 0.5))  # deg/s, positive roll: right wing down
        await asyncio.sleep(0.5)
        seen["euler"] = await tel.attitude_euler()
        seen["rates"] = await tel.attitude_angular_velocity_body()
        await off.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.5))
        await asyncio.sleep(0.5)
        p = (await tel.position_velocity_ned()).position
        seen["p1"] = np.array([p.north_m, p.east_m, p.down_m])

        await off.stop()  # MAVSDK sends DO_SET_MODE Hold
        for _ in range(40):
            if await tel.flight_mode() == FlightMode.HOLD:
                break
            await asyncio.sleep(0.05)
        seen["mode_after_stop"] = await tel.flight_mode()
        seen["FlightMode"] = FlightMode
    return seen


def test_mavsdk_arms_flies_offboard_rates_and_stops_to_hold():
    port = _free_udp_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gameflight.cli",
            "sitl",
            "missions/viviani.yaml",
            "--mavlink",
            f"udpout:127.0.0.1:{port}",
            "--duration",
            "60",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        seen = asyncio.run(asyncio.wait_for(_scenario(port), timeout=60.0))
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
    FlightMode = seen["FlightMode"]
    assert seen["armed"]
    assert seen["mode_in_offboard"] == FlightMode.OFFBOARD
    a = (0.5 / 0.35 - 1.0) * G  # m/s^2 up, from the thrust model of quad_690g
    climb = seen["climb"]
    assert 0.5 * a * 1.2**2 < -climb.position.down_m < 0.5 * a * 1.7**2, climb
    assert a * 1.2 < -climb.velocity.down_m_s < a * 1.7, climb
    # 20 deg/s for 0.5 s: about 10 deg of right roll (MAVSDK's own Euler angles from ATTITUDE)
    assert 6.0 < seen["euler"].roll_deg < 14.0, seen["euler"]
    assert abs(seen["euler"].pitch_deg) < 0.5
    assert seen["rates"].roll_rad_s == pytest.approx(math.radians(20.0), abs=1e-5)
    assert (seen["p1"] - seen["p0"]) @ seen["right0"] > 0.05  # it drifts to its right
    assert seen["mode_after_stop"] == FlightMode.HOLD
