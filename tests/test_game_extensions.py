"""The game's extensions wired through missions, vehicle files, plan, sitl and the pose sources (issue 9, items 2-3)."""

from __future__ import annotations

import math
import textwrap
from dataclasses import replace

import numpy as np
import pytest

from conftest import ROOT, run_gameflight
from gameflight import frames
from gameflight.config.disturbance import DisturbanceConfig
from gameflight.config.mission import IntegralSpec, load_mission
from gameflight.config.vehicle import DEFAULT_RATE_TIME_CONSTANT_S
from gameflight.core.controller import GameController
from gameflight.core.estimation import BodyRateFromAttitude, body_rate_between
from gameflight.errors import InputError, MissionError
from gameflight.planner import plan
from gameflight.pose.mavlink import MavlinkPoseSource
from gameflight.services.plan import plan_mission
from gameflight.services.sitl import fly_sitl
from gameflight.sim.flight import simulate
from gameflight.sim.world import make_controller
from support.tolerances import ACROSS_BUILDS_REL

VEHICLE = (ROOT / "configs" / "vehicles" / "quad_690g.yaml").as_posix()
VIVIANI = ROOT / "missions" / "viviani.yaml"
#: pinned: `gameflight sitl missions/viviani.yaml --json` max_error_m of the paper's game (issue 9 must not move it);
#: recorded on one library build, so compared to ACROSS_BUILDS_REL (tests/support/tolerances.py)
VIVIANI_MAX_ERROR_M = 0.0070689500448145445

GOOD = f"""\
version: 1
name: unit
reference:
  kind: viviani
  a: 1.0
game:
  alpha: 0.01
  beta: .inf
vehicle: {VEHICLE}
"""


def write(tmp_path, text, name="m.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


# ---- mission and vehicle keys ---------------------------------------------------------------
@pytest.mark.parametrize(
    "extra,integral,rate_lag",
    [
        ("", None, False),
        ("  integral: null\n", None, False),
        ("  integral: true\n", IntegralSpec(), False),
        ("  integral: {}\n  rate_lag: true\n", IntegralSpec(), True),
        ("  integral: {weight: 0.5, limit_m_s: 1.0}\n", IntegralSpec(weight=0.5, limit_m_s=1.0), False),
    ],
)
def test_game_keys_and_their_defaults(tmp_path, extra, integral, rate_lag):
    m = load_mission(write(tmp_path, GOOD.replace("  beta: .inf\n", "  beta: .inf\n" + extra)))
    assert m.game.integral == integral and m.game.rate_lag is rate_lag
    assert IntegralSpec() == IntegralSpec(weight=1.0, limit_m_s=2.0)
    assert m.vehicle_config.rate_loop.time_constant_s == DEFAULT_RATE_TIME_CONSTANT_S == (0.064, 0.064, 0.091)


@pytest.mark.parametrize(
    "extra,path,message",
    [
        ("  integral: {weight: -1}\n", "game.integral.weight", "greater than or equal to 0"),
        ("  integral: {limit_m_s: 0}\n", "game.integral.limit_m_s", "greater than 0"),
        ("  integral: {weight: 1, limit: 2}\n", "game.integral.limit", "unknown key"),
        ("  integral: 3\n", "game.integral", "valid dictionary"),
        ("  rate_lag: maybe\n", "game.rate_lag", "valid boolean"),
    ],
)
def test_bad_game_keys_are_named_with_their_line(tmp_path, extra, path, message):
    with pytest.raises(MissionError) as info:
        load_mission(write(tmp_path, GOOD.replace("  beta: .inf\n", "  beta: .inf\n" + extra)))
    (p,) = info.value.problems
    assert p.path == path and message in p.message and p.line == 9


def test_bad_rate_loop_is_named_in_the_vehicle_file(tmp_path):
    v = write(tmp_path, "version: 1\nname: v\nmass_kg: 1\nrate_loop:\n  time_constant_s: [0.05, 0.05, -1]\n", "v.yaml")
    with pytest.raises(MissionError) as info:
        load_mission(write(tmp_path, GOOD.replace(VEHICLE, v.as_posix())))
    (p,) = info.value.problems
    assert p.file == str(v) and p.path == "rate_loop.time_constant_s" and p.line == 5


def test_cli_plan_names_a_bad_game_key_exit_2(tmp_path):
    m = write(tmp_path, GOOD.replace("  beta: .inf\n", "  beta: .inf\n  integral: {weight: -1}\n"))
    res = run_gameflight("plan", m, "-o", tmp_path / "o.npz")
    assert res.returncode == 2 and "game.integral.weight" in res.stderr + res.stdout and "9" in res.stderr + res.stdout
    assert "Traceback" not in res.stderr and not (tmp_path / "o.npz").exists()


# ---- plan(mission) ------------------------------------------------------------------------------
def test_plan_passes_the_augmentation_with_the_delay_in_the_lag(tmp_path):
    v = write(
        tmp_path,
        "version: 1\nname: v\nmass_kg: 1\nrate_loop: {time_constant_s: [0.03, 0.04, 0.05], delay_s: 0.01}\n",
        "v.yaml",
    )
    text = GOOD.replace(VEHICLE, v.as_posix()).replace(
        "  beta: .inf\n", "  beta: .inf\n  integral: {weight: 0.5, limit_m_s: 0.7}\n  rate_lag: true\n"
    )
    m = load_mission(write(tmp_path, text))
    s = plan(m)
    aug = s.augmentation
    assert s.meta["format_version"] == 2 and aug.blocks == ["integral", "rate_lag"] and aug.n_state == 16
    assert aug.integral_weight == 0.5 and aug.integral_limit == 0.7
    np.testing.assert_allclose(aug.rate_lag_s, (0.04, 0.05, 0.06), rtol=1e-12)  # T + delay per axis
    assert GameController(s).integral_limit == 0.7


def test_integral_without_the_lag_model_is_refused_on_a_vehicle_that_declares_its_rate_loop(tmp_path):
    """Integral action alone diverges under a 40 ms rate lag (docs/robustness.md): a vehicle file that states
    its rate loop makes ``game.integral`` without ``game.rate_lag`` an input error (exit 2, nothing written)."""
    v = write(
        tmp_path, "version: 1\nname: lagged\nmass_kg: 1\nrate_loop: {time_constant_s: [0.04, 0.04, 0.04]}\n", "v.yaml"
    )
    alone = GOOD.replace(VEHICLE, v.as_posix()).replace("  beta: .inf\n", "  beta: .inf\n  integral: true\n")
    with pytest.raises(MissionError) as info:
        plan(load_mission(write(tmp_path, alone, "alone.yaml")))
    (p,) = info.value.problems
    assert p.path == "game.integral" and "game.rate_lag: true" in p.message and "40/40/40 ms" in p.message
    res = run_gameflight("plan", tmp_path / "alone.yaml", "-o", tmp_path / "o.npz")
    assert res.returncode == 2 and "game.rate_lag: true" in res.stderr + res.stdout and "Traceback" not in res.stderr
    assert not (tmp_path / "o.npz").exists()
    # with the lag model, or without the integral, or on a vehicle file silent about its rate loop: planned
    assert plan(load_mission(write(tmp_path, alone.replace("integral: true", "integral: true\n  rate_lag: true"))))
    assert plan(load_mission(write(tmp_path, GOOD.replace(VEHICLE, v.as_posix()), "paper.yaml")))
    assert plan(load_mission(write(tmp_path, GOOD.replace("  beta: .inf\n", "  beta: .inf\n  integral: true\n"))))


def test_paper_mission_plans_the_version_1_schedule_and_with_game_keeps_extensions():
    m = load_mission(VIVIANI)
    assert not m.game.extended
    off = plan(m.with_extensions(False, False))
    on = m.with_extensions(True, True)
    assert on.with_game(alpha=0.02).game.integral == IntegralSpec() and on.with_game(alpha=0.02).game.rate_lag
    assert off.meta["format_version"] == 1 and off.K.shape[2] == 10
    np.testing.assert_array_equal(off.K, plan(m).K)


def test_plan_reports_the_extensions(tmp_path):
    m = write(tmp_path, GOOD.replace("  beta: .inf\n", "  beta: .inf\n  integral: true\n  rate_lag: true\n"))
    ext = plan_mission(m, output=tmp_path / "s.npz").summary["game_extensions"]
    assert ext["blocks"] == ["integral", "rate_lag"] and ext["n_state"] == 16
    assert ext["integral_weight"] == 1.0 and ext["integral_limit_m_s"] == 2.0
    assert ext["rate_lag_s"] == list(DEFAULT_RATE_TIME_CONSTANT_S) and ext["rate_loop_delay_s"] == 0.0
    paper = plan_mission(VIVIANI, output=tmp_path / "p.npz").summary["game_extensions"]
    assert paper == {"blocks": [], "n_state": 10}


# ---- body rates from attitudes ------------------------------------------------------------------
def _closed_form(q0, omega, t):
    """q0 (x) [cos(|w| t / 2), sin(|w| t / 2) w / |w|]: the attitude after a constant body rate w for t."""
    n = np.linalg.norm(omega)
    half = 0.5 * n * t
    dq = np.concatenate([[math.cos(half)], math.sin(half) * np.asarray(omega) / n])
    w0, x0, y0, z0 = q0
    w1, x1, y1, z1 = dq
    return np.array(
        [
            w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1,
            w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
            w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1,
            w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1,
        ]
    )


@pytest.mark.parametrize("omega", [(0.3, -1.2, 2.5), (4.0, 0.0, 0.0), (1e-7, 2e-7, -1e-7)])
def test_body_rate_between_inverts_a_constant_rotation(omega):
    q0 = np.array([0.9, 0.1, -0.3, 0.2])
    q0 /= np.linalg.norm(q0)
    for dt in (1 / 240, 0.1):
        q1 = _closed_form(q0, omega, dt)
        np.testing.assert_allclose(body_rate_between(q0, q1, dt), omega, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(body_rate_between(q0, -q1, dt), omega, rtol=1e-9, atol=1e-12)  # q ~ -q
    np.testing.assert_allclose(body_rate_between(q0, q0, 0.01), np.zeros(3), atol=1e-12)  # at rest


def test_causal_body_rate_estimate_of_a_stream():
    omega = np.array([0.5, -0.8, 1.5])
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    est = BodyRateFromAttitude()
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(1 / 300, 1 / 200, 50))  # irregular stamps, as mocap arrivals
    out = [est.update(tk, _closed_form(q0, omega, tk) * (-1) ** k) for k, tk in enumerate(t)]
    assert np.array_equal(out[0], np.zeros(3))  # nothing to difference yet
    np.testing.assert_allclose(np.array(out[1:]), np.tile(omega, (49, 1)), rtol=1e-9)
    assert np.array_equal(est.update(t[-1], q0), out[-1])  # a repeated stamp changes nothing
    with pytest.raises(InputError):
        BodyRateFromAttitude(time_constant_s=-1.0)


class _Msg:
    def __init__(self, kind, **fields):
        self._kind = kind
        self.__dict__.update(fields)

    def get_type(self):
        return self._kind


def test_mavlink_pose_carries_the_autopilots_rates_in_flu():
    frd = (0.1, 0.2, -0.3)
    flu = frames.frd_to_flu(np.array(frd))
    src = MavlinkPoseSource("local_position")
    src.feed(
        _Msg(
            "ATTITUDE_QUATERNION", q1=1.0, q2=0.0, q3=0.0, q4=0.0, rollspeed=frd[0], pitchspeed=frd[1], yawspeed=frd[2]
        ),
        1.0,
    )
    pose = src.feed(_Msg("LOCAL_POSITION_NED", x=1.0, y=2.0, z=-3.0, vx=0.0, vy=0.0, vz=0.0, time_boot_ms=10), 1.001)
    np.testing.assert_array_equal(pose.omega_flu, flu)
    np.testing.assert_array_equal(pose.omega_flu, [0.1, -0.2, 0.3])
    odo = MavlinkPoseSource("odometry")
    fields = dict(q=[1.0, 0.0, 0.0, 0.0], frame_id=1, child_frame_id=1, x=0.0, y=0.0, z=-1.0, vx=0.0, vy=0.0, vz=0.0)
    pose = odo.feed(_Msg("ODOMETRY", rollspeed=frd[0], pitchspeed=frd[1], yawspeed=frd[2], time_usec=5, **fields), 2.0)
    np.testing.assert_array_equal(pose.omega_flu, flu)
    pose = odo.feed(_Msg("ODOMETRY", rollspeed=math.nan, pitchspeed=0.0, yawspeed=0.0, time_usec=6, **fields), 2.1)
    assert pose.omega_flu is None  # unknown rates (NaN) are not invented


# ---- the controller's anti-windup for downstream limits -------------------------------------------
def test_note_clipped_undoes_the_last_integration():
    m = load_mission(VIVIANI).with_extensions(integral=True)
    s = plan(m)
    ctrl = GameController(s, dt=0.005)
    x = s.x_nom[100]
    p = x[0:3] + np.array([0.1, 0.0, -0.2])
    ctrl.command(s.t[100], p, x[3:6], x[6:10])
    np.testing.assert_allclose(ctrl.xi, 0.005 * np.array([0.1, 0.0, -0.2]))
    ctrl.command(s.t[101], p, x[3:6], x[6:10])
    ctrl.note_clipped(True)  # the second command was clipped downstream: frozen
    np.testing.assert_allclose(ctrl.xi, 0.005 * np.array([0.1, 0.0, -0.2]))
    assert ctrl.integrator_frozen_count == 1
    ctrl.note_clipped(True)  # once per command only
    np.testing.assert_allclose(ctrl.xi, 0.005 * np.array([0.1, 0.0, -0.2]))


# ---- sitl -------------------------------------------------------------------------------------------
def test_sitl_paper_figure_unchanged_and_extensions_switchable():
    paper = fly_sitl(VIVIANI)
    assert paper.summary["max_error_m"] == pytest.approx(VIVIANI_MAX_ERROR_M, rel=ACROSS_BUILDS_REL, abs=0)
    assert paper.summary["game_extensions"] == {"blocks": [], "n_state": 10}
    off = fly_sitl(VIVIANI, integral=False, rate_lag_aware=False)
    assert off.summary["max_error_m"] == paper.summary["max_error_m"]  # same process: bit for bit
    both = fly_sitl(VIVIANI, integral=True, rate_lag_aware=True)
    ext = both.summary["game_extensions"]
    assert ext["blocks"] == ["integral", "rate_lag"] and ext["n_state"] == 16 and ext["integrator_frozen_ticks"] > 0
    with pytest.raises(InputError, match="--schedule"):
        fly_sitl(VIVIANI, schedule=ROOT / "no.npz", integral=True)


def test_sitl_extended_game_removes_a_hover_mismatch_under_a_lag():
    """40 ms plant rate lag (modelled: the vehicle's rate_loop set to it) and the thrust bias of a 0.35-vs-0.5
    hover-throttle mismatch, tau_D = (0.35/0.5 - 1) g: the paper's game flies ~30 cm low, the extended one
    within 2.5 cm over [6, 14] s (benchmarks/extensions_sitl.py measures 29.8 and 1.7 cm)."""
    m = load_mission(VIVIANI)
    loop = m.vehicle_config.rate_loop.model_copy(update={"time_constant_s": (0.04, 0.04, 0.04)})
    m = m.model_copy(update={"vehicle_config": m.vehicle_config.model_copy(update={"rate_loop": loop})})
    sitl = m.sitl.model_copy(
        update={
            "plant": m.sitl.plant.model_copy(update={"rate_time_constant_s": 0.04}),
            "disturbance": DisturbanceConfig(thrust_bias_m_s2=(0.35 / 0.5 - 1.0) * m.g),
        }
    )
    errors = {}
    for name, on in (("paper", False), ("extended", True)):
        mm = m.with_extensions(integral=on, rate_lag=on)
        s = plan(mm)
        r = simulate(mm, s, make_controller("game", s, mm), sitl=sitl)
        errors[name] = r.summary(window=(6.0, 14.0)).max_error_m
    assert errors["paper"] > 0.25 and errors["extended"] < 0.025, errors


def test_cli_sitl_options_reported(tmp_path):
    res = run_gameflight("sitl", VIVIANI, "--integral", "--no-rate-lag-aware")
    assert res.returncode == 0, res.stderr
    assert "game extensions" in res.stdout and "integral: 13 states" in res.stdout


# ---- the fly session ----------------------------------------------------------------------------
def test_session_resets_at_the_switch_feeds_rates_and_freezes_while_the_shaper_clips():
    from gameflight.config.fly import FlyConfig
    from gameflight.core.references import Reference
    from gameflight.core.references.hover import Hover
    from gameflight.flight.failsafe import FailsafeMonitor, SetpointShaper
    from gameflight.flight.session import Phase, Session
    from gameflight.link import px4
    from gameflight.planner import plan_reference
    from gameflight.pose.base import Pose

    sched, _ = plan_reference(
        Reference(Hover((0.0, 0.0, 1.0), 2.0)), alpha=0.01, beta=math.inf, rate_hz=100.0, integral=True, rate_lag=0.05
    )
    vehicle = load_mission(VIVIANI).vehicle_config
    ctrl = GameController(sched, dt=0.01)
    seen = []
    command = ctrl.command
    ctrl.command = lambda t, p, v, q, omega=None: seen.append(omega) or command(t, p, v, q, omega=omega)
    cfg = FlyConfig(rate_hz=100.0, prestream_s=0.3, hold_s=0.2, max_position_error_m=None)
    s = Session(
        ctrl,
        sched.horizon,
        SetpointShaper(vehicle),
        FailsafeMonitor(cfg.pose_timeout_s, cfg.heartbeat_timeout_s),
        cfg,
        arm=True,
        land=False,
        now=0.0,
        dialect=px4.Px4Dialect(),
    )
    armed = px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | px4.MAV_MODE_FLAG_SAFETY_ARMED
    s.on_heartbeat(0.0, armed, px4.POSCTL.custom_mode)
    w = np.array([0.01, -0.02, 0.0])

    def pose(t, z):
        return Pose(t, np.array([0.0, 0.0, z]), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), omega_flu=w)

    s.on_pose(pose(0.34, 1.0))
    s.on_heartbeat(0.35, armed, px4.POSCTL.custom_mode)
    s.tick(0.35)  # prestream done, already armed: switching
    assert s.phase is Phase.SWITCHING
    ctrl.xi = np.array([0.3, 0.3, 0.3])  # something left from before the switch
    s.on_ack(0.36, px4.MAV_CMD_DO_SET_MODE, px4.MAV_RESULT_ACCEPTED)
    assert s.phase is Phase.TRACKING and np.array_equal(ctrl.xi, np.zeros(3))  # reset at schedule time 0
    s.on_pose(pose(0.37, 0.9))
    s.tick(0.37)
    assert seen[-1] is w and not s.shaper.last_saturated
    np.testing.assert_allclose(ctrl.xi, [0.0, 0.0, -0.001])  # integrated: 0.01 s x -0.1 m
    s.on_pose(pose(0.38, -20.0))  # far below: the thrust asked for clips at max_throttle
    s.tick(0.38)
    assert s.shaper.last_saturated
    np.testing.assert_allclose(ctrl.xi, [0.0, 0.0, -0.001])  # frozen
    s.on_pose(Pose(0.39, np.array([0.0, 0.0, 1.0]), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])))  # no rates
    s.tick(0.39)
    assert s.reason is not None and s.reason.key == "non-finite command" and "body rates" in s.detail


def test_section_v_flies_the_paper_game_whatever_the_mission_asks():
    from gameflight.sim.reproduce import _paper
    from gameflight.sim.sweep import SweepSpec, fly_pair

    assert load_mission(ROOT / "missions" / "viviani_px4.yaml").game.extended
    assert not _paper(ROOT / "missions" / "viviani_px4.yaml").game.extended
    spec = SweepSpec(mission_path=str(ROOT / "missions" / "viviani_px4.yaml"), alphas=(0.01,), betas=(math.inf,))
    on, off = fly_pair(spec, 0.01, math.inf)[0], fly_pair(replace(spec, paper_game=True), 0.01, math.inf)[0]
    assert on["status"] == off["status"] == "ok" and on["max_error_m"] != off["max_error_m"]
