"""The flyer's MAVLink side on a real loopback socket (what SET_ATTITUDE_TARGET and the forwarded ODOMETRY carry),
and the autopilot dialect against pymavlink's own PX4 tables."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gameflight.core.quat import quat_to_rot
from gameflight.errors import InputError
from gameflight.flight.autopilot import AutopilotLink
from gameflight.flight.failsafe import Setpoint
from gameflight.flight.mavsdk_backend import mavsdk_url
from gameflight.link import px4
from gameflight.link.ardupilot import ArduPilotDialect
from gameflight.link.connection import MavConnection
from gameflight.link.dialect import AutopilotDialect, CommandResult, command_result_name
from gameflight.link.dialects import MAV_AUTOPILOT_NAMES, dialect_for
from gameflight.pose.base import Pose

#: real processes, real sockets or wall-clock bounds: the xdist group "realtime" (tests/conftest.py)
pytestmark = pytest.mark.realtime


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
    [
        ("udpin:127.0.0.1:14540", "udpin://127.0.0.1:14540"),
        ("udpout:10.0.0.2:14550", "udpout://10.0.0.2:14550"),
        ("tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
        ("/dev/ttyACM0:921600", "serial:///dev/ttyACM0:921600"),
    ],
)
def test_mavsdk_url_spelling(url, expected):
    assert mavsdk_url(url) == expected


# ------------------------------------------------------------------ the autopilot dialect


@pytest.fixture(scope="module")
def mavutil():
    from gameflight.link.connection import mavlink_module

    return mavlink_module()


def _pymavlink_name(px4_name: str) -> str:
    """pymavlink's spelling of a PX4 mode name (``AUTO.LOITER`` -> ``LOITER``, FOLLOW_TARGET -> FOLLOWME)."""
    return {"AUTO.FOLLOW_TARGET": "FOLLOWME"}.get(px4_name, px4_name.removeprefix("AUTO."))


def test_px4_dialect_decodes_every_mode_as_pymavlink_does(mavutil):
    dialect = px4.Px4Dialect()
    assert mavutil.px4_map, "pymavlink's PX4 mode map is empty"
    for name, (base, main, sub) in mavutil.px4_map.items():
        custom = px4.Px4Mode(main, sub).custom_mode
        assert mavutil.interpret_px4_mode(base, custom) == name
        mode = dialect.decode_mode(custom)
        assert (mode.main, mode.sub) == (main, sub) and mode.custom_mode == custom
        assert _pymavlink_name(mode.name) == name
        assert dialect.in_offboard(custom) == (name == "OFFBOARD")


@pytest.mark.parametrize("key", ["OFFBOARD", "LOITER", "LAND"])
def test_px4_dialect_mode_requests_match_pymavlink_px4_map(mavutil, key):
    dialect = px4.Px4Dialect()
    mode = {"OFFBOARD": dialect.offboard_mode, "LOITER": dialect.hold_mode, "LAND": dialect.land_mode}[key]
    _, main, sub = mavutil.px4_map[key]
    for armed in (False, True):
        spec = dialect.mode_request(mode, armed)
        assert spec.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE
        base = mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        )
        assert spec.params == (float(base), float(main), float(sub))
    assert dialect.decode_mode(mode.custom_mode) == mode


def test_px4_dialect_arm_disarm_and_parameters(mavutil):
    dialect = px4.Px4Dialect()
    assert dialect.autopilot_type == mavutil.mavlink.MAV_AUTOPILOT_PX4 == 12
    arm, disarm = dialect.arm_request(), dialect.force_disarm_request()
    assert arm.command == disarm.command == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    assert arm.params == (1.0,) and disarm.params == (0.0, 21196.0)
    assert (dialect.hover_param.name, dialect.hover_param.low, dialect.hover_param.high) == ("MPC_THR_HOVER", 0.1, 0.8)
    assert dialect.hover_param.contains(0.45) and not dialect.hover_param.contains(0.85)
    assert dialect.offboard_loss_param == "COM_OF_LOSS_T" and dialect.stream_before_switch
    assert dialect.is_armed(mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED | 1) and not dialect.is_armed(1)
    assert dialect.target_ids(7, 1) == (7, 1)
    assert isinstance(dialect, AutopilotDialect)


def test_mavlink_common_numbers_of_the_dialect_layer_are_pymavlinks(mavutil):
    for r in CommandResult:
        assert int(r) == getattr(mavutil.mavlink, f"MAV_RESULT_{r.name}")
    assert command_result_name(99) == "MAV_RESULT(99)"
    for value, entry in mavutil.mavlink.enums["MAV_AUTOPILOT"].items():
        if value in MAV_AUTOPILOT_NAMES:
            assert MAV_AUTOPILOT_NAMES[value] == entry.name


class _Heartbeat:
    def __init__(self, autopilot):
        self.autopilot = autopilot


def test_dialect_for_chooses_px4_and_ardupilot_and_refuses_others_naming_them():
    assert isinstance(dialect_for(_Heartbeat(px4.MAV_AUTOPILOT_PX4)), px4.Px4Dialect)
    assert isinstance(dialect_for(_Heartbeat(px4.MAV_AUTOPILOT_ARDUPILOTMEGA)), ArduPilotDialect)
    assert isinstance(dialect_for(_Heartbeat(px4.MAV_AUTOPILOT_PX4), "px4"), px4.Px4Dialect)  # forced, agrees
    assert isinstance(dialect_for(_Heartbeat(px4.MAV_AUTOPILOT_GENERIC), "px4"), px4.Px4Dialect)
    with pytest.raises(InputError) as err:
        dialect_for(_Heartbeat(px4.MAV_AUTOPILOT_GENERIC))
    assert err.value.exit_code == 2
    assert "MAV_AUTOPILOT_GENERIC (0)" in str(err.value) and "nothing was commanded" in str(err.value)
    with pytest.raises(InputError, match="--autopilot"):
        dialect_for(_Heartbeat(px4.MAV_AUTOPILOT_PX4), "inav")
    with pytest.raises(InputError, match=r"MAV_AUTOPILOT \(99\)"):
        dialect_for(_Heartbeat(99))


@pytest.mark.parametrize("module", ["session", "loop"])
def test_the_session_holds_no_px4_names(module):
    """Modes, mode numbers and parameters are the dialect's: none of PX4's in the session's or its loop's code."""
    import ast
    import importlib
    import inspect

    tree = ast.parse(inspect.getsource(importlib.import_module(f"gameflight.flight.{module}")))
    code_strings = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)]
    docstrings = {
        ast.get_docstring(n, clean=False)
        for n in ast.walk(tree)
        if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef))
    }
    literals = [s for s in code_strings if s not in docstrings]
    for word in ("OFFBOARD", "AUTO.", "LOITER", "MPC_", "COM_OF"):
        assert not any(word in s for s in literals), word
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} | {
        n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)
    }
    assert "px4" not in names and not any(n.startswith("MAV_") for n in names)
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names} | {
        n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
    }
    assert not any("px4" in (m or "") for m in imported)


# ------------------------------------------------------------------ the one assembly, over either backend


class _FakeLink:
    """A link that answers the set-up (heartbeat, telemetry rates, one parameter) and records every command."""

    def __init__(self, autopilot, hover):
        self.autopilot, self.hover, self.tag = autopilot, hover, " (fake)"
        self.target = None
        self.commands, self.params, self.closed = [], [], False

    def wait_heartbeat(self, timeout_s):
        self.target = (1, 1)
        hb = type("HB", (), {})()
        hb.autopilot, hb.base_mode, hb.custom_mode = self.autopilot, 1, px4.POSCTL.custom_mode
        return hb

    def request_telemetry(self, mode, rate_hz, timeout_s, retries):
        return []

    def read_param(self, name, timeout_s, retries):
        self.params.append(name)
        return self.hover

    def send_command(self, request, target=None):
        self.commands.append(request)

    def close(self):
        self.closed = True


@pytest.fixture()
def x500_setup(tmp_path):
    from gameflight.services.fly import prepare_flight

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    mission = tmp_path / "hover_x500.yaml"
    mission.write_text(
        f"version: 1\nname: hover-x500\nreference: {{kind: hover, position: [0.0, 0.0, 1.0], duration_s: 2.0}}\n"
        f"game: {{alpha: 0.01}}\nvehicle: {root / 'configs' / 'vehicles' / 'x500.yaml'}\n"
    )
    return prepare_flight(mission, log_dir=tmp_path / "log")


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
@pytest.mark.parametrize(
    "hover, message",
    [
        (0.85, r"MPC_THR_HOVER = 0.85 lies outside its range \[0.1, 0.8\] \(PX4\)"),
        (0.05, r"MPC_THR_HOVER = 0.05 lies outside its range"),
    ],
)
def test_the_hover_parameter_is_read_through_the_dialect_and_range_checked_on_both_backends(
    x500_setup, monkeypatch, backend, hover, message
):
    from gameflight.errors import LinkError
    from gameflight.services import fly as service

    link = _FakeLink(px4.MAV_AUTOPILOT_PX4, hover)
    monkeypatch.setitem(service.LINK_OPENERS, backend, lambda *args: link)
    x500_setup.backend = backend
    events = []
    with pytest.raises(LinkError, match=message):
        service.fly(x500_setup, "udpin:127.0.0.1:0", arm=True, on_event=lambda level, text: events.append(text))
    assert link.params == ["MPC_THR_HOVER"] and link.commands == [] and link.closed
    # the fake link logs nothing, so the set-up's empty log folder is removed (and said so) after the refusal
    assert events[0] == "autopilot system 1 component 1, mode POSCTL (fake)"
    assert [e for e in events[1:] if "empty log folder" not in e] == []


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_the_assembly_refuses_an_unknown_autopilot_before_any_command_on_both_backends(
    x500_setup, monkeypatch, backend
):
    from gameflight.services import fly as service

    link = _FakeLink(px4.MAV_AUTOPILOT_GENERIC, 0.45)
    monkeypatch.setitem(service.LINK_OPENERS, backend, lambda *args: link)
    x500_setup.backend = backend
    with pytest.raises(InputError, match=r"MAV_AUTOPILOT_GENERIC \(0\)"):
        service.fly(x500_setup, "udpin:127.0.0.1:0", arm=True)
    assert link.commands == [] and link.params == [] and link.closed


def test_mavsdk_refuses_ardupilot_and_pymavlink_checks_guid_options_before_any_command(x500_setup, monkeypatch):
    from gameflight.services import fly as service

    link = _FakeLink(px4.MAV_AUTOPILOT_ARDUPILOTMEGA, 0.45)
    monkeypatch.setitem(service.LINK_OPENERS, "mavsdk", lambda *args: link)
    x500_setup.backend = "mavsdk"
    with pytest.raises(InputError, match="--backend mavsdk cannot fly ArduPilot"):
        service.fly(x500_setup, "udpin:127.0.0.1:0", arm=True)
    assert link.commands == [] and link.params == [] and link.closed
    link = _FakeLink(px4.MAV_AUTOPILOT_ARDUPILOTMEGA, 0.45)  # every parameter reads 0.45: GUID_OPTIONS 0
    monkeypatch.setitem(service.LINK_OPENERS, "pymavlink", lambda *args: link)
    x500_setup.backend = "pymavlink"
    with pytest.raises(InputError, match="GUID_OPTIONS = 0.45: bit 3") as err:
        service.fly(x500_setup, "udpin:127.0.0.1:0", arm=True)
    assert err.value.exit_code == 2 and "Set GUID_OPTIONS = 8" in str(err.value)
    assert link.commands == [] and link.params[-1] == "GUID_OPTIONS" and link.closed
