"""The simulated ArduCopter on a simulated clock, fed encoded messages: ``thrust`` read as ArduCopter reads it.

quad_690g hovers at throttle 0.35. With GUID_OPTIONS = 0 (ArduPilot's default)
the thrust field is a climb rate: 0.75 climbs at 1.25 m/s and 0.5 holds the
altitude, although 0.5 is well above the hover throttle. With bit 3 set, 0.5
is thrust, and the vehicle accelerates upwards at (0.5 / 0.35 - 1) g; a thrust
at or below 0 idles the motors (a fast descent).
"""

from __future__ import annotations

import pytest

from gameflight.config.mission import load_mission
from gameflight.config.vehicle_sim import VehicleSimOptions
from gameflight.link import px4
from gameflight.link.connection import mavlink_module
from gameflight.vehicle_sim.ardupilot import ArduCopterSimDialect
from gameflight.vehicle_sim.vehicle import build_vehicle_sim

G = 9.80665


class _Copter:
    def __init__(self):
        ml = mavlink_module().mavlink
        self.sim = build_vehicle_sim(
            load_mission("missions/viviani.yaml"),
            VehicleSimOptions(),
            ml.MAVLink(None, srcSystem=1, srcComponent=1),
            dialect=ArduCopterSimDialect(guid_options=0),
        )
        self.peer = ml.MAVLink(None, srcSystem=255, srcComponent=191)
        self.t = 0.0

    def send(self, msg):
        decoded = self.peer.decode(bytearray(msg.pack(self.peer)))
        return self.sim.handle(decoded, self.t)

    def ack(self, cmd, *params) -> int:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        (ack,) = [
            m for m in self.send(self.peer.command_long_encode(1, 1, cmd, 0, *p)) if m.get_type() == "COMMAND_ACK"
        ]
        return ack.result

    def stream(self, thrust: float, seconds: float, rate_hz: float = 50.0) -> None:
        for _ in range(int(round(seconds * rate_hz))):
            self.send(self.peer.set_attitude_target_encode(0, 1, 1, 128, [1.0, 0, 0, 0], 0.0, 0.0, 0.0, thrust))
            self.t += 1.0 / rate_hz
            self.sim.update(self.t)

    @property
    def vz(self) -> float:
        return float(self.sim.state.v[2])


def test_climb_rate_reading_without_bit_3_and_thrust_with_it():
    c = _Copter()
    assert c.sim.mode_name == "LOITER"
    assert c.ack(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1) == px4.MAV_RESULT_ACCEPTED
    assert c.ack(px4.MAV_CMD_DO_SET_MODE, 1, 4) == px4.MAV_RESULT_ACCEPTED and c.sim.mode_name == "GUIDED"
    assert c.ack(px4.MAV_CMD_DO_SET_MODE, 1, 6) == px4.MAV_RESULT_DENIED  # RTL: not simulated
    c.stream(0.75, 2.0)  # a climb rate of (0.75 - 0.5) * 2 * 2.5 m/s
    assert c.vz == pytest.approx(1.25, abs=0.05) and c.sim.state.p[2] > 1.5
    c.stream(0.5, 2.0)  # holds its altitude, well above the hover throttle
    z = c.sim.state.p[2]
    c.stream(0.5, 1.0)
    assert abs(c.vz) < 0.02 and abs(c.sim.state.p[2] - z) < 0.02
    # GUID_OPTIONS bit 3 by PARAM_SET: the same 0.5 is now thrust
    (pv,) = c.send(c.peer.param_set_encode(1, 1, b"GUID_OPTIONS", 8.0, px4.MAV_PARAM_TYPE_INT32))
    assert pv.param_value == 8.0
    v0 = c.vz
    c.stream(0.5, 0.5)
    assert (c.vz - v0) / 0.5 == pytest.approx((0.5 / 0.35 - 1.0) * G, rel=0.1)
    v0 = c.vz
    c.stream(-0.2, 0.3)  # at or below 0: motors at idle
    assert (c.vz - v0) / 0.3 == pytest.approx(-G, rel=0.1)
