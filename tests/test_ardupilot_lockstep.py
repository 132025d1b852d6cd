"""ArduPilot (issue 13): the flyer against the simulated ArduCopter on a simulated clock (tests/support/lockstep.py).

The same assembly ``gameflight fly`` runs (services.fly.fly_over) chooses the
ArduPilot dialect from the heartbeat (MAV_AUTOPILOT_ARDUPILOTMEGA), checks
GUID_OPTIONS bit 3 before arming, flies GUIDED and hands over to BRAKE. The
vehicle is :class:`gameflight.vehicle_sim.ardupilot.ArduCopterSimDialect`.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import ROOT
from gameflight.config.fly import FlyConfig
from gameflight.config.mission import load_mission
from gameflight.core.quat import quat_to_rot
from gameflight.errors import InputError
from gameflight.flight.failsafe import EndReason
from gameflight.link import ardupilot, px4
from gameflight.planner import plan
from gameflight.services.fly import flight_config
from gameflight.vehicle_sim.ardupilot import ArduCopterSimDialect
from support.lockstep import Lockstep

pytestmark = pytest.mark.slow

MISSION = ROOT / "missions" / "viviani.yaml"
GUIDED, BRAKE = int(ardupilot.CopterMode.GUIDED), int(ardupilot.CopterMode.BRAKE)


@pytest.fixture(scope="module")
def viviani():
    mission = load_mission(MISSION)
    return mission, plan(mission)


def _config(mission, **overrides) -> FlyConfig:
    hold_s = overrides.pop("hold_s", None)
    cfg = flight_config(mission, hold_s=hold_s)
    return FlyConfig.model_validate({**cfg.model_dump(), **overrides})


def _errors_6_14(mission, run) -> tuple[float, float]:
    """Max position error (m) over schedule time [6, 14] s: of the poses the flyer used, and of the true state."""
    path = mission.build_reference().path
    rows = run.rows
    t_pose = rows["t_flight"] - (rows["t"] - rows["pose_t"])
    w = (t_pose >= 6.0) & (t_pose <= 14.0)
    assert w.sum() >= 8.0 * 200 - 1
    used = np.linalg.norm(rows["p"][w] - path.derivatives(t_pose[w])[0], axis=1).max()
    t_true = run.truth_t - run.t0
    wt = (t_true >= 6.0) & (t_true <= 14.0)
    true = np.linalg.norm(run.truth_p[wt] - path.derivatives(t_true[wt])[0], axis=1).max()
    return float(used), float(true)


def _inbox(run, mtype: str) -> list:
    return [(t, m) for t, m in run.vehicle_inbox if m.get_type() == mtype]


def test_viviani_in_guided_tracks_within_2_cm_and_hands_over_to_brake(viviani):
    mission, schedule = viviani
    dialect = ArduCopterSimDialect(guid_options=ardupilot.GUID_OPTIONS_THRUST_AS_THRUST)
    with Lockstep(mission, schedule, _config(mission, hold_s=0.5), dialect=dialect) as ls:
        run = ls.fly(arm=True)
    print(f"\n[ardupilot viviani] {run.sim_s:.2f} s simulated in {run.wall_s:.2f} s wall")
    r = run.result
    assert run.error is None, run.error
    assert r.reason is EndReason.COMPLETED and r.handover_mode == "BRAKE" and r.handover_acked is True, r
    used, true = _errors_6_14(mission, run)
    print(f"max position error over [6, 14] s: poses used {100 * used:.3f} cm, vehicle truth {100 * true:.3f} cm")
    assert used < 0.02 and true < 0.02
    # ArduCopter's modes on the wire: DO_SET_MODE(param2 = GUIDED 4), then BRAKE 17
    switch = run.commands(px4.MAV_CMD_DO_SET_MODE)
    assert [int(m.param2) for _, m in switch] == [GUIDED, BRAKE]
    assert all(int(m.param1) & px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED for _, m in switch)
    modes = [text for _, text in run.vehicle_events if text.startswith("mode ")]
    assert modes == ["mode LOITER -> GUIDED", "mode GUIDED -> BRAKE"], modes
    # the check came first (PARAM_REQUEST_READ GUID_OPTIONS), GUID_OPTIONS was not set; GUID_TIMEOUT was set to
    # fly.offboard_loss_s (0.5 s) for the flight and restored to ArduPilot's 3 s after
    sets = [(m.param_id, m.param_value) for _, m in _inbox(run, "PARAM_SET")]
    assert sets == [("GUID_TIMEOUT", 0.5), ("GUID_TIMEOUT", 3.0)], sets
    arm = run.commands(px4.MAV_CMD_COMPONENT_ARM_DISARM)
    reads = [t for t, m in _inbox(run, "PARAM_REQUEST_READ") if m.param_id == "GUID_OPTIONS"]
    assert reads and arm and reads[0] < arm[0][0]
    # thrust never at or below 0, rates only (attitude ignored)
    sp = [m for _, m in _inbox(run, "SET_ATTITUDE_TARGET")]
    assert all(m.type_mask == px4.TYPE_MASK_BODY_RATES_THRUST for m in sp)
    assert min(m.thrust for m in sp) >= ardupilot.THRUST_FLOOR_NORM - 1e-6
    assert ("info", "autopilot system 1 component 1, mode LOITER") in run.events


def test_guid_options_bit_3_clear_is_refused_before_arming(viviani):
    mission, schedule = viviani
    dialect = ArduCopterSimDialect(guid_options=1)  # bit 0 only (a user's own option)
    with Lockstep(mission, schedule, _config(mission, hold_s=0.0), dialect=dialect) as ls:
        run = ls.fly(arm=True)
        armed = ls.sim.armed
    assert run.result is None and isinstance(run.error, InputError), run.error
    assert run.error.exit_code == 2
    text = str(run.error)
    print(f"\n{text}")
    assert "GUID_OPTIONS = 1" in text and "GUID_OPTIONS = 9" in text and "--set-params" in text
    assert "nothing was commanded" in text
    commanded = {int(m.command) for _, m in _inbox(run, "COMMAND_LONG")}
    assert commanded <= {px4.MAV_CMD_SET_MESSAGE_INTERVAL}, commanded  # telemetry rates only: no arm, no mode
    assert not _inbox(run, "PARAM_SET") and not _inbox(run, "SET_MODE")
    assert not armed and dialect._params["GUID_OPTIONS"].value == 1


def test_set_params_sets_guid_options_flies_and_restores_it(viviani):
    mission, schedule = viviani
    dialect = ArduCopterSimDialect(guid_options=0)  # ArduPilot's default
    with Lockstep(mission, schedule, _config(mission, hold_s=0.5), dialect=dialect) as ls:
        run = ls.fly(arm=True, set_params=True)
    assert run.error is None, run.error
    r = run.result
    assert r.reason is EndReason.COMPLETED and r.handover_mode == "BRAKE" and r.handover_acked is True, r
    used, true = _errors_6_14(mission, run)
    assert used < 0.02 and true < 0.02
    sets = [(t, m) for t, m in _inbox(run, "PARAM_SET") if m.param_id == "GUID_OPTIONS"]
    assert [(m.param_id, m.param_value, m.param_type) for _, m in sets] == [
        ("GUID_OPTIONS", 8.0, px4.MAV_PARAM_TYPE_INT32),
        ("GUID_OPTIONS", 0.0, px4.MAV_PARAM_TYPE_INT32),
    ]
    arm = run.commands(px4.MAV_CMD_COMPONENT_ARM_DISARM)
    brake = [t for t, m in run.commands(px4.MAV_CMD_DO_SET_MODE) if int(m.param2) == BRAKE]
    assert sets[0][0] < arm[0][0] and brake and sets[1][0] > brake[-1]  # set before arming, restored after BRAKE
    assert dialect._params["GUID_OPTIONS"].value == 0
    texts = [t for _, t in run.events]
    assert "GUID_OPTIONS set to 8 (was 0; restored at the end)" in texts and "GUID_OPTIONS restored to 0" in texts


def test_a_stalled_setpoint_stream_ends_in_guided_levelled_at_its_altitude(viviani):
    """The setpoints stop reaching the vehicle 4 s into GUIDED (the flyer goes on): after GUID_TIMEOUT the
    simulated ArduCopter stays in GUIDED, levels at its yaw and holds its altitude, as ``angle_control_run`` does."""
    mission, schedule = viviani
    timeout_s = 0.5  # fly.offboard_loss_s: fly sets GUID_TIMEOUT (here 1 s) to it for the flight
    dialect = ArduCopterSimDialect(guid_options=8, guid_timeout_s=1.0)
    stall: dict = {}
    samples: list = []

    def deliver(msg) -> bool:
        return not (msg.get_type() == "SET_ATTITUDE_TARGET" and "t" in stall)

    def on_step(ls, t):
        t_guided = next((tt for tt, text in ls.sim.events if text == "mode LOITER -> GUIDED"), None)
        if t_guided is not None and "t" not in stall and ls.vehicle_now() >= t_guided + 4.0:
            stall["t"] = ls.vehicle_now()
        samples.append((ls.vehicle_now(), ls.sim.state.p[2], ls.sim.state.v[2], quat_to_rot(ls.sim.state.q)[2, 2]))

    from gameflight.config.fly import DivergenceConfig

    # the flyer keeps flying blind (until its hover-throttle estimate pins, 7.2 s in; no distance limit, no
    # divergence rule), its disturbance observer off: a vehicle that no longer follows looks like a push to it,
    # the shifted thrust pins the estimate sooner and the flyer's hand-over would come before the 2 s of GUIDED
    # levelling this test watches
    observer = {"enabled": False}
    cfg = _config(
        mission,
        hold_s=0.0,
        max_position_error_m=100.0,
        divergence=DivergenceConfig(enabled=False),
        disturbance_observer=observer,
    )
    with Lockstep(mission, schedule, cfg, dialect=dialect, vehicle_filter=deliver, on_step=on_step) as ls:
        ls.fly(arm=True)
        events = list(ls.sim.events)
        last = ls.sim.setpoint  # the timed-out setpoint keeps the arrival time of the last one delivered
    assert last.level_hold and last.t <= stall["t"]
    t_stall = last.t
    timeouts = [(t, text) for t, text in events if "timeout" in text]
    assert len(timeouts) == 1 and timeouts[0][1] == "guided timeout: no setpoint for 0.5 s, levelling", events
    t_out = timeouts[0][0]
    assert timeout_s < t_out - t_stall <= timeout_s + 0.01
    # still GUIDED until the flyer's own hand-over (it never saw a mode change)
    modes = [(t, text) for t, text in events if text.startswith("mode ")]
    assert all(t > t_out + 2.0 for t, text in modes if text.startswith("mode GUIDED ->")), modes
    s = np.array(samples)
    after = s[(s[:, 0] >= t_out + 1.5) & (s[:, 0] <= t_out + 2.0)]
    z_out = float(np.interp(t_out, s[:, 0], s[:, 1]))
    print(
        f"\nGUID_TIMEOUT {t_out - t_stall:.3f} s after the stall; "
        f"1.5-2 s later |vz| <= {np.abs(after[:, 2]).max():.3f} m/s"
    )
    assert np.abs(after[:, 2]).max() < 0.05 and np.all(after[:, 3] > np.cos(np.radians(2.0)))  # level, not climbing
    assert np.abs(after[:, 1] - z_out).max() < 0.3


# --------------------------------------------------------------------------- the simulated ArduCopter's reading


class _Sat:
    def __init__(self, type_mask=128, q=(1.0, 0.0, 0.0, 0.0), rates=(0.1, -0.2, 0.3), thrust=0.5):
        self.type_mask, self.q, self.thrust = type_mask, list(q), thrust
        self.body_roll_rate, self.body_pitch_rate, self.body_yaw_rate = rates


def _dialect(guid_options: int) -> ArduCopterSimDialect:
    from gameflight.config.vehicle_sim import VehicleSimOptions

    d = ArduCopterSimDialect(guid_options=guid_options)
    d.parameters(VehicleSimOptions(), 0.35)
    return d


def test_thrust_is_a_climb_rate_without_bit_3_and_thrust_with_it():
    d = _dialect(0)
    assert d.read_attitude_target(_Sat(thrust=0.5), 0.0).climb_rate_m_s == 0.0
    assert d.read_attitude_target(_Sat(thrust=1.0), 0.0).climb_rate_m_s == pytest.approx(2.5)  # WPNAV_SPEED_UP
    assert d.read_attitude_target(_Sat(thrust=0.0), 0.0).climb_rate_m_s == pytest.approx(-1.5)  # WPNAV_SPEED_DN
    assert d.read_attitude_target(_Sat(thrust=0.75), 0.0).climb_rate_m_s == pytest.approx(1.25)
    d._params["GUID_OPTIONS"].value = 8  # PARAM_SET changes the live table
    sp = d.read_attitude_target(_Sat(thrust=0.42), 0.0)
    assert sp.climb_rate_m_s is None and sp.thrust_norm == pytest.approx(0.42)
    assert d.read_attitude_target(_Sat(thrust=-0.5), 0.0).thrust_norm == 0.0  # at or below 0: idle
    np.testing.assert_allclose(d.read_attitude_target(_Sat(), 0.0).omega_flu, [0.1, 0.2, -0.3])  # FRD -> FLU


def test_what_arducopter_refuses_is_refused():
    d = _dialect(8)
    assert d.read_attitude_target(_Sat(type_mask=128 | 64), 0.0) is None  # THROTTLE_IGNORE
    assert d.read_attitude_target(_Sat(type_mask=128 | 1), 0.0) is None  # a partial rate mask
    assert d.read_attitude_target(_Sat(type_mask=0, q=(0.9, 0, 0, 0)), 0.0) is None  # not a unit quaternion
    assert d.read_attitude_target(_Sat(thrust=float("nan")), 0.0) is None
    sp = d.read_attitude_target(_Sat(type_mask=0), 0.0)  # an attitude: flown, the rates feed-forward only
    assert sp.q_enu_flu is not None and sp.omega_flu is None
    assert np.all(d.read_attitude_target(_Sat(type_mask=128 | 7), 0.0).omega_flu == 0.0)  # nothing: zero rates


def test_the_flyer_dialect_numbers():
    from gameflight.link.dialects import dialect_for

    class Hb:
        autopilot = px4.MAV_AUTOPILOT_ARDUPILOTMEGA

    d = dialect_for(Hb())
    assert d.name == "ArduPilot" and d.in_offboard(4) and not d.in_offboard(5)
    assert d.decode_mode(17).name == "BRAKE" and d.decode_mode(99).name == "MODE(99)"
    req = d.mode_request(d.offboard_mode, armed=True)
    assert req.command == px4.MAV_CMD_DO_SET_MODE and req.params == (129.0, 4.0, 0.0)
    assert d.hold_mode.name == "BRAKE" and d.land_mode.custom_mode == 9
    assert d.hover_param.name == "MOT_THST_HOVER" and d.hover_param.contains(0.35) and not d.hover_param.contains(0.7)
    assert d.offboard_loss_param == "GUID_TIMEOUT" and d.offboard_loss_default_s == 3.0
    (req,) = d.required_params
    assert req.name == "GUID_OPTIONS" and not req.satisfied_by(0) and req.satisfied_by(8) and req.fixed(5) == 13
    assert d.thrust_floor_norm > 0.0 and d.backends == ("pymavlink",)


def test_hover_throttle_auto_reads_mot_thst_hover_and_land_ends_in_land(tmp_path):
    """x500's vehicle file says ``hover_throttle: auto``: on ArduCopter it is MOT_THST_HOVER (true 0.45, reported
    0.45); the 1 m hover settles within 3 cm at thrust 0.45 and ``--land`` ends the flight in LAND (9)."""
    from gameflight.config.vehicle_sim import VehicleSimOptions

    path = tmp_path / "hover_x500.yaml"
    path.write_text(
        "version: 1\nname: hover-x500\nreference: {kind: hover, position: [0.0, 0.0, 1.0], duration_s: 8.0}\n"
        f"game: {{alpha: 0.01}}\nvehicle: {ROOT / 'configs' / 'vehicles' / 'x500.yaml'}\n"
    )
    mission = load_mission(path)
    schedule = plan(mission)
    cfg = FlyConfig.model_validate({**flight_config(mission, hold_s=0.0, land=True).model_dump()})
    options = VehicleSimOptions(true_hover_throttle=0.45, reported_hover_throttle=0.45)
    dialect = ArduCopterSimDialect(guid_options=8)
    with Lockstep(mission, schedule, cfg, options=options, dialect=dialect) as ls:
        run = ls.fly(arm=True)
    r = run.result
    assert run.error is None, run.error
    assert "hover throttle MOT_THST_HOVER = 0.450" in [text for _, text in run.events]
    assert r.reason is EndReason.COMPLETED and r.handover_mode == "LAND" and r.handover_acked is True, r
    assert [int(m.param2) for _, m in run.commands(px4.MAV_CMD_DO_SET_MODE)] == [GUIDED, 9]
    t_true = run.truth_t - run.t0
    late = (t_true >= 5.5) & (t_true <= 7.0)
    err = np.linalg.norm(run.truth_p[late] - np.array([0.0, 0.0, 1.0]), axis=1)
    print(f"\n[ardupilot hover] max error over [5.5, 7] s: {100 * err.max():.2f} cm")
    assert err.max() < 0.03


def test_the_thrust_sent_to_ardupilot_never_reaches_zero():
    """The link floors the thrust at the dialect's thrust_floor_norm (ArduPilot 0.01; PX4 0: unchanged)."""
    from gameflight.flight.autopilot import AutopilotLink
    from gameflight.flight.failsafe import Setpoint

    class _Mav:
        def __init__(self):
            self.sent = []

        def set_attitude_target_send(self, *args):
            self.sent.append(args)

    class _Conn:
        def __init__(self):
            self.listeners, self.mav = [], _Mav()

    conn = _Conn()
    link = AutopilotLink(conn, clock=lambda: 0.0)
    link.target = (1, 1)
    link.send_setpoint(Setpoint(omega_frd=np.zeros(3), thrust_norm=0.0))
    link.thrust_floor_norm = ardupilot.THRUST_FLOOR_NORM
    link.send_setpoint(Setpoint(omega_frd=np.zeros(3), thrust_norm=0.0))
    link.send_setpoint(Setpoint(omega_frd=np.zeros(3), thrust_norm=0.4))
    assert [args[-1] for args in conn.mav.sent] == [0.0, ardupilot.THRUST_FLOOR_NORM, 0.4]
