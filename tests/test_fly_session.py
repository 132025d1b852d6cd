"""The fly session's logic without I/O: setpoint shaping, the NaN guard, the phase machine and its failsafes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gameflight.config.fly import FlyConfig
from gameflight.config.vehicle import ThrustModel, Vehicle
from gameflight.core.controller import GameController
from gameflight.core.schedule import Schedule
from gameflight.core.state import G_STANDARD, Command
from gameflight.flight.failsafe import EndReason, FailsafeMonitor, NonFiniteCommand, SetpointShaper
from gameflight.flight.session import Phase, Session
from gameflight.link import px4
from gameflight.pose.base import Pose

G = G_STANDARD
HOVER = 0.35
VEH = Vehicle(
    name="t",
    mass_kg=0.7,
    thrust=ThrustModel(hover_throttle=HOVER, min_throttle=0.05, max_throttle=0.95),
    max_body_rate_rad_s=(4.0, 3.0, 2.0),
)
ARMED = px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | px4.MAV_MODE_FLAG_SAFETY_ARMED
OFFBOARD = px4.OFFBOARD.custom_mode
POSCTL = px4.POSCTL.custom_mode


def hover_schedule(horizon=1.0, z=1.0):
    n = 11
    t = np.linspace(0.0, horizon, n)
    x = np.zeros((n, 10))
    x[:, 2] = z
    x[:, 6] = 1.0
    u = np.zeros((n, 4))
    u[:, 0] = G
    k = np.zeros((n, 4, 10))
    k[:, 0, 2] = 2.0  # tau = g - 2 (z - z*): a real, if tiny, gain
    return Schedule(t=t, K=k, x_nom=x, u_nom=u)


def pose_at(t, p=(0.0, 0.0, 1.0)):
    return Pose(t, np.asarray(p, float), np.zeros(3), np.array([1.0, 0, 0, 0]))


# ------------------------------------------------------------------ shaping


def test_shaper_thrust_is_the_linear_model_and_clips_with_counts():
    s = SetpointShaper(VEH, g=G)
    assert s.shape(Command(G, np.zeros(3))).thrust_norm == pytest.approx(HOVER)
    assert s.shape(Command(1.5 * G, np.zeros(3))).thrust_norm == pytest.approx(1.5 * HOVER)
    assert s.shape(Command(10 * G, np.zeros(3))).thrust_norm == pytest.approx(0.95)
    assert s.shape(Command(0.0, np.zeros(3))).thrust_norm == pytest.approx(0.05)
    assert (s.counts.thrust_high, s.counts.thrust_low, s.counts.any, s.counts.setpoints) == (1, 1, 2, 4)


def test_shaper_uses_the_autopilot_hover_throttle():
    s = SetpointShaper(VEH, hover_override=0.6, g=G)
    assert s.shape(Command(G, np.zeros(3))).thrust_norm == pytest.approx(0.6)
    assert s.hover().thrust_norm == pytest.approx(0.6)


def test_shaper_rates_flu_to_frd_and_clip_per_axis():
    s = SetpointShaper(VEH, g=G)
    sp = s.shape(Command(G, np.array([0.5, 0.25, -0.125])))
    np.testing.assert_allclose(sp.omega_frd, [0.5, -0.25, 0.125])  # (p, -q, -r)
    sp = s.shape(Command(G, np.array([-9.0, 9.0, 9.0])))
    np.testing.assert_allclose(sp.omega_frd, [-4.0, -3.0, -2.0])
    assert s.counts.rate == [1, 1, 1]


@pytest.mark.parametrize(
    "tau, omega", [(math.nan, (0, 0, 0)), (G, (0, math.inf, 0)), (G, (0, 0, -math.inf)), (math.inf, (0, 0, 0))]
)
def test_nan_guard_refuses_non_finite_commands(tau, omega):
    with pytest.raises(NonFiniteCommand):
        SetpointShaper(VEH, g=G).shape(Command(tau, np.asarray(omega, float)))


# ------------------------------------------------------------------ the phase machine


def make_session(cfg=None, arm=True, land=False, horizon=1.0):
    cfg = cfg or FlyConfig(rate_hz=100.0, prestream_s=0.5, hold_s=0.2)
    ctrl = GameController(hover_schedule(horizon))
    s = Session(
        ctrl,
        horizon,
        SetpointShaper(VEH, g=G),
        FailsafeMonitor(cfg.pose_timeout_s, cfg.heartbeat_timeout_s),
        cfg,
        arm=arm,
        land=land,
        now=0.0,
        dialect=px4.Px4Dialect(),
    )
    s.on_heartbeat(0.0, px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, POSCTL)
    return s


def run(s, t0, t1, dt=0.01, pose=True, heartbeat_mode=None, until=None):
    """Tick from t0 to t1, feeding a fresh pose (and a 1 Hz heartbeat) each period; return the outputs."""
    outs = []
    t = t0
    while t < t1 - 1e-12:
        if pose:
            s.on_pose(pose_at(t))
        if heartbeat_mode is not None and abs(t - round(t)) < dt / 2:
            s.on_heartbeat(t, ARMED if s.armed else 1, heartbeat_mode)
        outs.append((t, s.tick(t)))
        if until is not None and until(s):
            break
        t = round(t + dt, 9)
    return outs


def test_prestream_arm_switch_track_hold_handover():
    s = make_session()
    outs = run(s, 0.0, 0.5)
    assert all(o.setpoint is not None and o.command is None for _, o in outs)
    assert all(o.setpoint.thrust_norm == pytest.approx(HOVER) and not o.setpoint.omega_frd.any() for _, o in outs)
    out = s.tick(0.5)
    assert (
        s.phase is Phase.ARMING
        and out.command.command == px4.MAV_CMD_COMPONENT_ARM_DISARM
        and out.command.params == (1.0,)
    )
    s.on_ack(0.52, px4.MAV_CMD_COMPONENT_ARM_DISARM, px4.MAV_RESULT_ACCEPTED)
    out = s.tick(0.53)
    assert s.phase is Phase.SWITCHING
    assert out.command.command == px4.MAV_CMD_DO_SET_MODE and out.command.params == (float(ARMED), 6.0, 0.0)
    assert out.setpoint is not None  # the stream goes on while the switch is asked
    s.on_ack(0.55, px4.MAV_CMD_DO_SET_MODE, px4.MAV_RESULT_ACCEPTED)
    s.on_pose(pose_at(0.56, p=(0.0, 0.0, 0.9)))
    out = s.tick(0.56)
    assert s.phase is Phase.TRACKING
    assert out.t_flight == pytest.approx(0.01)  # the schedule clock starts at the ACK
    assert s.describe(out).tau == pytest.approx(G + 2.0 * 0.1)  # u* - K e with e_z = -0.1
    outs = run(s, 0.57, 1.56, heartbeat_mode=OFFBOARD)
    assert s.phase is Phase.FINAL_HOLD
    outs = run(s, 1.56, 1.80, heartbeat_mode=OFFBOARD, until=lambda s: s.phase is Phase.HANDOVER)
    t_end, out = outs[-1]
    assert s.phase is Phase.HANDOVER and t_end == pytest.approx(1.55 + 0.2, abs=0.011)
    assert out.command.params == (float(ARMED), 4.0, 3.0)  # AUTO.LOITER
    s.on_ack(t_end + 0.01, px4.MAV_CMD_DO_SET_MODE, px4.MAV_RESULT_ACCEPTED)
    assert s.done and s.reason is EndReason.COMPLETED and s.handover_acked


def start_tracking(s, t_ack=0.6):
    run(s, 0.0, 0.51)
    s.on_ack(0.52, px4.MAV_CMD_COMPONENT_ARM_DISARM, px4.MAV_RESULT_ACCEPTED)
    s.on_pose(pose_at(0.53))
    s.tick(0.53)
    s.on_ack(t_ack, px4.MAV_CMD_DO_SET_MODE, px4.MAV_RESULT_ACCEPTED)
    assert s.phase is Phase.TRACKING


def test_land_after_completion_with_land_option():
    s = make_session(land=True)
    start_tracking(s)
    outs = run(s, 0.61, 2.0, heartbeat_mode=OFFBOARD, until=lambda s: s.phase is Phase.HANDOVER)
    assert outs[-1][1].command.params[1:] == (4.0, 6.0)  # AUTO.LAND


def test_pose_timeout_commands_hold_within_one_period_after_the_timeout():
    s = make_session()
    start_tracking(s)
    run(s, 0.61, 0.8, heartbeat_mode=OFFBOARD)
    last_pose = s.pose.t
    outs = run(s, 0.8, 1.2, pose=False, until=lambda s: s.phase is not Phase.TRACKING)
    t_fail, out = outs[-1]
    assert s.reason is EndReason.POSE_TIMEOUT
    assert 0.1 < t_fail - last_pose <= 0.1 + 0.011
    assert out.command.params == (float(ARMED), 4.0, 3.0)
    assert out.setpoint.thrust_norm == pytest.approx(HOVER) and not out.setpoint.omega_frd.any()


def test_non_finite_pose_ends_in_hold_and_never_sends_nan():
    s = make_session()
    start_tracking(s)
    s.on_pose(Pose(0.61, np.array([0.0, math.nan, 1.0]), np.zeros(3), np.array([1.0, 0, 0, 0])))
    out = s.tick(0.61)
    assert s.reason is EndReason.NON_FINITE and s.phase is Phase.HANDOVER
    assert out.setpoint.is_finite() and out.command.params[1:] == (4.0, 3.0)


def test_offboard_temporarily_rejected_is_retried_then_refused_with_hold():
    cfg = FlyConfig(rate_hz=100.0, prestream_s=0.5, command_retries=3)
    s = make_session(cfg)
    run(s, 0.0, 0.51)
    s.on_ack(0.52, px4.MAV_CMD_COMPONENT_ARM_DISARM, px4.MAV_RESULT_ACCEPTED)
    sent = []
    t = 0.53
    while s.phase is Phase.SWITCHING and t < 3.0:
        s.on_pose(pose_at(t))
        out = s.tick(t)
        if out.command is not None and out.command.name == "offboard":
            sent.append(out.command.attempt)
            s.on_ack(t + 0.005, px4.MAV_CMD_DO_SET_MODE, px4.MAV_RESULT_TEMPORARILY_REJECTED)
        t += 0.01
    assert sent == [0, 1, 2]
    assert s.reason is EndReason.OFFBOARD_REFUSED and s.phase is Phase.HANDOVER


def test_no_ack_to_arm_gives_up_without_a_mode_change():
    cfg = FlyConfig(rate_hz=100.0, prestream_s=0.5, command_retries=2, ack_timeout_s=0.1)
    s = make_session(cfg)
    outs = run(s, 0.0, 1.5, heartbeat_mode=POSCTL, until=lambda s: s.done)
    cmds = [o.command for _, o in outs if o.command is not None]
    # no heartbeat since the arm: the vehicle may be armed, so fly disarms it (not forced), never a mode change
    assert [c.name for c in cmds] == ["arm", "arm", "disarm", "disarm"]
    assert cmds[-1].command == px4.MAV_CMD_COMPONENT_ARM_DISARM and cmds[-1].params == (0.0,)
    assert s.reason is EndReason.ARM_REFUSED and s.handover_mode == "disarm" and s.handover_acked is False


def test_arming_seen_in_the_heartbeat_counts_without_its_ack():
    """Issue 22 item 10: the ARM's ACK never comes, but the heartbeat says armed: armed, the switch is asked."""
    cfg = FlyConfig(rate_hz=100.0, prestream_s=0.5, command_retries=3, ack_timeout_s=0.1)
    s = make_session(cfg)
    run(s, 0.0, 0.55, heartbeat_mode=POSCTL)
    assert s.phase is Phase.ARMING and s.arm_sent
    s.on_heartbeat(0.56, ARMED, POSCTL)
    out = s.tick(0.57)
    assert s.phase is Phase.SWITCHING and s.reason is None
    assert out.command.name == "offboard"


def test_an_armed_vehicle_whose_switch_is_refused_is_disarmed_on_the_ground():
    """fly armed it, OFFBOARD was never accepted nor seen: disarmed (not held armed on the ground)."""
    cfg = FlyConfig(rate_hz=100.0, prestream_s=0.5, command_retries=2, ack_timeout_s=0.1)
    s = make_session(cfg)
    run(s, 0.0, 0.55, heartbeat_mode=POSCTL)
    s.on_ack(0.56, px4.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    s.on_heartbeat(0.57, ARMED, POSCTL)
    outs = run(s, 0.57, 1.2, until=lambda s: s.phase is Phase.HANDOVER)
    assert s.reason is EndReason.OFFBOARD_REFUSED and s.handover_mode == "disarm"
    out = s.tick(1.21)
    assert out.command.name == "disarm" and out.command.params == (0.0,) and out.setpoint is None
    s.on_heartbeat(1.25, 1, POSCTL)  # disarmed, its ACK lost
    s.tick(1.26)
    assert s.done and s.handover_acked is True
    assert not any(o.command is not None and o.command.name == "hold" for _, o in outs)


def test_heartbeat_loss_ends_the_flight_in_hold():
    cfg = FlyConfig(rate_hz=100.0, prestream_s=0.5, heartbeat_timeout_s=0.8)
    s = make_session(cfg)
    s.on_heartbeat(0.45, px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, POSCTL)  # arming wants one <= 0.4 s old
    start_tracking(s)
    s.on_heartbeat(0.6, ARMED, OFFBOARD)
    outs = run(s, 0.61, 3.0, until=lambda s: s.phase is not Phase.TRACKING)
    assert s.reason is EndReason.HEARTBEAT_LOST
    assert outs[-1][0] == pytest.approx(1.41, abs=0.011)
    assert outs[-1][1].command.params[1:] == (4.0, 3.0)


def test_pilot_leaving_offboard_is_respected():
    s = make_session()
    start_tracking(s)
    s.on_heartbeat(0.65, ARMED, POSCTL)
    s.on_pose(pose_at(0.66))
    out = s.tick(0.66)
    assert s.reason is EndReason.LEFT_OFFBOARD and s.done
    assert out.command is None and out.setpoint is None


def test_a_stale_heartbeat_from_before_the_switch_does_not_count_as_leaving_offboard():
    s = make_session()
    start_tracking(s)  # the last heartbeat said POSCTL, before the ACK
    s.on_pose(pose_at(0.61))
    s.tick(0.61)
    assert s.phase is Phase.TRACKING


def test_signal_sends_hold():
    s = make_session()
    start_tracking(s)
    s.request_stop("SIGTERM")
    s.on_pose(pose_at(0.61))
    out = s.tick(0.61)
    assert s.reason is EndReason.INTERRUPTED and out.command.params[1:] == (4.0, 3.0)


def test_without_arm_waits_for_someone_to_arm():
    s = make_session(arm=False)
    run(s, 0.0, 0.6)
    assert s.phase is Phase.WAIT_ARMED
    s.on_heartbeat(0.6, ARMED, POSCTL)
    out = s.tick(0.61)
    assert s.phase is Phase.SWITCHING and out.command.name == "offboard"


def test_a_failing_pose_source_ends_in_hold():
    s = make_session()
    start_tracking(s)
    s.pose_failed(0.61, "SDK gone")
    out = s.tick(0.61)
    assert s.reason is EndReason.POSE_SOURCE_FAILED and out.command.params[1:] == (4.0, 3.0)


def test_dashboard_renders_the_flight_state():
    import io

    from rich.console import Console

    from gameflight.cli.fly_dashboard import Dashboard
    from gameflight.flight.loop import LoopStats
    from gameflight.pose.base import PoseStats

    class _Link:
        def stats_dict(self):
            return {"sent": 10, "received": 20, "bad": 0, "forwarded": 0}

    class _Src:
        name = "udp://127.0.0.1:5005"
        stats = PoseStats(received=7, dropped={"length": 2})

    buf = io.StringIO()
    console = Console(file=buf, force_terminal=True, width=100)
    s = make_session()
    start_tracking(s)
    s.on_pose(pose_at(0.61, p=(0.0, 0.03, 1.0)))
    out = s.describe(s.tick(0.61))
    with Dashboard(console, "test flight", _Link(), _Src()) as dash:
        dash(s, out, LoopStats(ticks=5))
    text = buf.getvalue()
    assert "tracking" in text and "3.0 cm" in text and "7 ok, 2 dropped" in text and "sent 10" in text


class _DashLink:
    def stats_dict(self):
        return {"sent": 1, "received": 2, "bad": 0, "forwarded": 0}


class _DashSource:
    name = "mavlink"

    @property
    def stats(self):
        from gameflight.pose.base import PoseStats

        return PoseStats(received=3, dropped={})


def _frame(s, out, now):
    """One dashboard frame (what the terminal shows), rendered on the session's clock at ``now``."""
    import io

    from rich.console import Console

    from gameflight.cli.fly_dashboard import Dashboard

    buf = io.StringIO()
    console = Console(file=buf, width=140, color_system=None)
    dash = Dashboard(console, "t", _DashLink(), _DashSource(), clock=lambda: now)  # its Live is never entered
    dash.observe(out)
    console.print(dash._render(s, out))
    return buf.getvalue()


def test_dashboard_before_tracking_shows_mode_armed_state_countdown_and_no_nan():
    """Waiting to be armed: the vehicle's mode and armed state, the seconds left to arm, '—' (never 'nan cm')."""
    s = make_session(arm=False)
    outs = run(s, 0.0, 0.51)
    assert s.phase is Phase.WAIT_ARMED
    t_wait = s.phase_since
    text = _frame(s, outs[-1][1], now=t_wait + 12.0)
    assert "POSCTL, disarmed" in text
    assert f"arm the vehicle within {s.arm_wait_s - 12.0:.0f} s" in text  # 30 s to arm: 18 s left
    assert "nan" not in text.lower()
    line = next(ln for ln in text.splitlines() if "position error" in ln)
    assert "—" in line and "cm" not in line
    assert "thrust" in text and f"{HOVER:.3f} of 1" in text  # the hover setpoint streamed before the switch
    assert "altitude" in text and "1.00 m" in text


def test_dashboard_while_tracking_shows_offboard_altitude_thrust_and_error():
    s = make_session()
    start_tracking(s)
    s.on_heartbeat(0.61, ARMED, OFFBOARD)
    s.on_pose(pose_at(0.61, p=(0.0, 0.0, 1.2)))
    out = s.describe(s.tick(0.61))
    text = _frame(s, out, now=0.62)
    assert "OFFBOARD, ARMED" in text
    assert "1.20 m (reference 1.00 m)" in text
    assert "20.0 cm (max 20.0 cm)" in text
    # tau = g - 2 (z - z*) = g - 0.4 (the schedule's gain); thrust = hover * tau / g
    tau = G - 2.0 * 0.2
    assert f"{HOVER * tau / G:.3f} of 1, tau {tau:.2f} m/s^2" in text
    assert "nan" not in text.lower()


def test_dashboard_before_any_heartbeat_says_so():
    s = make_session()
    s.custom_mode = None  # as before the first heartbeat
    text = _frame(s, None, now=0.0)
    assert "no heartbeat yet" in text and "nan" not in text.lower()


def test_phase_lines_without_a_dashboard_say_how_long_there_is_to_arm():
    import io

    from rich.console import Console

    from gameflight.cli.fly_dashboard import PhasePrinter
    from gameflight.flight.loop import LoopStats

    buf = io.StringIO()
    printer = PhasePrinter(Console(file=buf, width=120, color_system=None))
    s = make_session(arm=False)
    for k in range(60):  # 0.6 s at 100 Hz, a fresh pose each period: prestream, then waiting to be armed
        t = k * 0.01
        s.on_pose(pose_at(t))
        printer(s, s.tick(t), LoopStats(ticks=k + 1))
    assert buf.getvalue().splitlines() == [
        "fly: prestream",
        f"fly: wait armed: arm the vehicle within {s.arm_wait_s:.0f} s",
    ]


def test_dashboard_shows_a_loop_below_its_rate_and_the_scheduling_it_got():
    """While the rate watch is in an episode the loop-rate row says BELOW RATE, how slow and since when; the
    scheduling row says what the loop got; back at rate, the time spent below stays on the row."""
    import io

    from rich.console import Console

    from gameflight.cli.fly_dashboard import Dashboard
    from gameflight.flight.loop import LoopStats, Scheduling
    from gameflight.flight.watch import RateWatch

    s = make_session()
    start_tracking(s)
    s.on_pose(pose_at(0.61, p=(0.0, 0.03, 1.0)))
    out = s.describe(s.tick(0.61))
    watch = RateWatch(200.0)
    for i in range(200):  # 1 s at 200 Hz, then 1 s at 100 Hz: an episode from t = 100 + 1.1 s
        watch.sent(100.0 + 0.005 * i)
    for i in range(100):
        watch.sent(101.0 + 0.010 * i)
    assert watch.below
    stats = LoopStats(ticks=300, overruns=100, rate=watch, scheduling=Scheduling("SCHED_FIFO", priority=10, cpu=(1,)))

    def frame(now):
        buf = io.StringIO()
        console = Console(file=buf, width=160, color_system=None)
        dash = Dashboard(console, "t", _DashLink(), _DashSource(), clock=lambda: now)
        console.print(dash._render(s, out, stats))
        return buf.getvalue()

    text = frame(102.0)
    assert "BELOW RATE: 100 Hz over 0.5 s for 0.9 s (100 overruns)" in text
    assert "SCHED_FIFO priority 10 on core 1" in text
    for i in range(1, 400):  # back at 200 Hz for 2 s: the episode ends
        watch.sent(102.0 + 0.005 * i)
    assert not watch.below
    assert "BELOW RATE" not in frame(104.0) and "s below rate so far" in frame(104.0)
