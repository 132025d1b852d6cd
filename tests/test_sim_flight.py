"""Closed-loop SITL flights of the paper's section V, the metrics, the log round trip, the sensors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gameflight.config.mission import load_mission
from gameflight.config.sitl import SensorConfig
from gameflight.core.state import State
from gameflight.planner import plan
from gameflight.sim.flight import simulate
from gameflight.sim.log import BASE_COLUMNS, read_log, score_log, write_flight_log
from gameflight.sim.metrics import score, wrap_angle
from gameflight.sim.sensors import PoseSensor

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


@pytest.fixture(scope="module")
def case1():
    mission = load_mission(MISSIONS / "viviani.yaml")
    schedule = plan(mission)
    return mission, schedule, simulate(mission, schedule)


@pytest.fixture(scope="module")
def case2():
    mission = load_mission(MISSIONS / "viviani_drag.yaml")
    schedule = plan(mission)
    return mission, schedule, simulate(mission, schedule)


def test_case1_no_disturbance_tracks_within_1cm(case1):
    mission, schedule, result = case1
    assert mission.game.alpha == 0.01 and math.isinf(mission.game.beta)
    assert result.meta["disturbance"] == "none"
    # Table 1: start at rest at the origin, the reference at [2, 0, 1.5]: 2.5 m initial error
    assert result.position_error[0] == pytest.approx(2.5, abs=1e-9)
    s = result.summary(window=(6.0, 14.0))
    assert s.max_error_m < 0.01, s
    assert s.window_s == (6.0, 14.0)


def test_case2_drag_and_rate_bias_within_5cm_and_03deg(case2):
    mission, schedule, result = case2
    assert (mission.game.alpha, mission.game.beta) == (0.0005, 0.001)
    assert "drag" in result.meta["disturbance"] and "rate bias" in result.meta["disturbance"]
    s = result.summary(window=(6.0, 14.0))
    assert s.max_error_m < 0.05, s
    assert s.max_yaw_error_deg < 0.3, s


def test_case2_disturbance_degrades_lqr_with_alpha_1(case2):
    """Paper V.A.2: alpha = 1, beta = inf under the same disturbance tracks far worse."""
    mission, _, result = case2
    from gameflight.config.mission import GameSpec

    weak = mission.model_copy(update={"game": GameSpec(alpha=1.0, beta=math.inf)})
    weak_result = simulate(weak, plan(weak))
    assert weak_result.summary(window=(6.0, 14.0)).max_error_m > 3 * result.summary(window=(6.0, 14.0)).max_error_m


def test_logged_flight_rescored_gives_same_figures(case2, tmp_path):
    _, _, result = case2
    path = write_flight_log(result, tmp_path / "flight.csv")
    log = read_log(path)
    header = path.read_text().splitlines()[1].split(",")
    assert header[: len(BASE_COLUMNS)] == list(BASE_COLUMNS)
    assert len(log) == len(result.t)
    assert score_log(log) == result.summary()
    assert score_log(log, window=(6.0, 14.0)) == result.summary(window=(6.0, 14.0))
    np.testing.assert_array_equal(log.stack("x", "y", "z"), result.p)


def test_metrics_closed_forms():
    t = np.linspace(0.0, 10.0, 1001)
    n = len(t)
    p_ref = np.zeros((n, 3))
    p = np.zeros((n, 3))
    p[:, 0] = 0.1  # constant 10 cm error
    p[t < 2.0, 1] = 1.0  # plus 1 m on y before t = 2 s
    yaw = np.full(n, np.pi - 0.01)
    yaw_ref = np.full(n, -np.pi + 0.01)  # 0.02 rad apart across the wrap
    u = np.zeros((n, 4))
    u[:, 0] = 2.0
    sat = np.zeros((n, 5), bool)
    sat[100:200, 3] = True
    s = score(t, p, p_ref, yaw, yaw_ref, u, np.zeros((n, 4)), sat, window=(3.0, None), tol_m=0.5)
    # ISE: 0.01 m^2 over 10 s + 1 m^2 up to the last sample before 2 s (1.99 s), half an interval more by the trapezoid
    assert s.ise_m2s == pytest.approx(0.1 + 1.99 + 0.005, abs=1e-9)
    assert s.effort == pytest.approx(4.0 * 10.0, rel=1e-12)
    assert s.window_s == (3.0, 8.0)
    assert s.max_error_m == pytest.approx(0.1) and s.rms_error_m == pytest.approx(0.1)
    assert s.max_yaw_error_deg == pytest.approx(np.degrees(0.02), rel=1e-9)
    assert s.convergence_time_s == pytest.approx(2.0)
    assert s.saturation_time_s == pytest.approx(1.0)
    never = score(t, p, p_ref, yaw, yaw_ref, u, u, window=(3.0, None), tol_m=0.05)
    assert never.convergence_time_s is None and never.effort == 0.0
    assert wrap_angle(np.array([3 * np.pi]))[0] == pytest.approx(-np.pi)


def test_savitzky_golay_velocity_exact_on_quadratic_motion():
    cfg = SensorConfig(velocity_from_pose=True, mocap_rate_hz=240.0, savgol_window=9, savgol_polyorder=2)
    sensor = PoseSensor(cfg, np.random.default_rng(0))
    a, v0 = np.array([0.5, -1.0, 2.0]), np.array([1.0, 0.2, -0.3])
    for j in range(20):
        t = j / 240.0
        sensor.sample(t, State(p=v0 * t + 0.5 * a * t**2, v=np.zeros(3), q=np.array([1.0, 0, 0, 0])))
    t_last = 19 / 240.0
    _, v, _ = sensor.measure(t_last)
    np.testing.assert_allclose(v, v0 + a * t_last, atol=1e-9)


def test_latency_delivers_the_pose_that_old():
    cfg = SensorConfig(latency_s=0.02, mocap_rate_hz=100.0)
    sensor = PoseSensor(cfg, np.random.default_rng(0))
    for j in range(10):
        sensor.sample(j / 100.0, State(p=np.array([j / 100.0, 0, 0]), v=np.zeros(3), q=np.array([1.0, 0, 0, 0])))
    p, _, _ = sensor.measure(0.09)
    assert p[0] == pytest.approx(0.07)


def test_noisy_late_sensors_still_fly_and_are_seeded(case1):
    mission, schedule, clean = case1
    sitl = mission.sitl.model_copy(
        update={
            "sensors": SensorConfig(pose_noise_m=0.001, latency_s=0.005, velocity_from_pose=True),
            "duration_s": 8.0,
        }
    )
    a = simulate(mission, schedule, sitl=sitl, rng=np.random.default_rng(3))
    b = simulate(mission, schedule, sitl=sitl, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(a.x, b.x)
    s = a.summary(window=(6.0, 8.0))
    assert s.max_error_m < 0.05
    assert s.max_error_m > clean.summary(window=(6.0, 8.0)).max_error_m  # noise and delay cost something


def test_mission_disturbance_section_is_typed(tmp_path):
    from gameflight.errors import MissionError

    text = (
        (MISSIONS / "viviani_drag.yaml")
        .read_text()
        .replace("body_rate_bias: {fraction_of_peak: 0.1}", "body_rate_bias: {fraction_of_peek: 0.1}")
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("../configs/", str(MISSIONS.parent / "configs") + "/"))
    with pytest.raises(MissionError) as err:
        load_mission(bad)
    assert "sitl.disturbance" in str(err.value) and "fraction_of_peek" in str(err.value)


def test_wind_preset_flies_and_depends_on_the_seed(case1):
    mission, schedule, _ = case1
    short = mission.sitl.model_copy(update={"duration_s": 8.0})
    a = simulate(mission, schedule, disturbance="wind", sitl=short, rng=np.random.default_rng(1))
    b = simulate(mission, schedule, disturbance="wind", sitl=short, rng=np.random.default_rng(2))
    assert "gusts" in a.meta["disturbance"]
    assert not np.array_equal(a.x, b.x)
    assert a.summary(window=(6.0, 8.0)).max_error_m < 0.5


def test_attitude_noise_rotation_matches_exponential_map():
    from gameflight.core.quat import quat_exp_step, quat_normalize
    from gameflight.sim.sensors import _rotate_body

    q = quat_normalize(np.array([0.8, -0.2, 0.5, 0.1]))
    r = np.array([0.003, -0.001, 0.002])
    np.testing.assert_allclose(_rotate_body(q, *r), quat_exp_step(q, r, 1.0), atol=1e-15)


class _RecordingController:
    """A real controller object (not a mock): a smooth open-loop command, and the times it was asked."""

    name = "recording"

    def __init__(self):
        self.times = []

    def command(self, t, p, v, q):
        from gameflight.core.state import G_STANDARD, Command

        self.times.append(t)
        return Command(G_STANDARD + 0.3 * np.sin(t), np.array([0.2 * np.cos(2 * t), -0.1, 0.05 * t]))


def test_controller_runs_at_the_mission_rate_with_zero_order_hold(case1):
    from gameflight.sim.plant import Plant

    mission, schedule, _ = case1
    sitl = mission.sitl.model_copy(update={"duration_s": 1.0})
    ctrl = _RecordingController()
    result = simulate(mission, schedule, ctrl, sitl=sitl)
    n = int(mission.rate_hz)  # 1 s
    np.testing.assert_allclose(ctrl.times, np.arange(n + 1) / mission.rate_hz, atol=1e-12)
    # the same commands held by hand on a fresh plant give the same states
    init = sitl.initial_state
    plant = Plant(
        sitl.plant,
        State(np.array(init.position, float), np.array(init.velocity, float), np.array(init.quaternion, float)),
        g=mission.g,
        vehicle=mission.vehicle_config,
    )
    ref = _RecordingController()
    for k in range(n):
        s = plant.state
        np.testing.assert_array_equal(result.x[k], s.as_vector())
        plant.step(ref.command(k / mission.rate_hz, s.p, s.v, s.q), 1.0 / mission.rate_hz)
    np.testing.assert_array_equal(result.x[n], plant.state.as_vector())
    assert result.u[3, 0] == pytest.approx(9.80665 + 0.3 * np.sin(3 / mission.rate_hz))


def test_non_finite_command_ends_the_flight_with_exit_4(case1):
    from gameflight.core.state import Command
    from gameflight.errors import FlightAborted

    class Broken:
        def command(self, t, p, v, q):
            return Command(float("nan") if t > 0.1 else 9.8, np.zeros(3))

    mission, schedule, _ = case1
    with pytest.raises(FlightAborted) as err:
        simulate(mission, schedule, Broken(), duration=1.0)
    assert err.value.exit_code == 4 and "t = 0.105 s" in str(err.value)


def test_streaming_log_writer_round_trips_rows_and_refuses_unknown_columns(tmp_path):
    from gameflight.sim.log import CsvLogWriter

    path = tmp_path / "s.csv"
    with CsvLogWriter(path, ("thrust_norm", "sat"), meta={"mission": "m"}, flush_every=1) as w:
        w.write_row({"t": 0.1, "x": 1 / 3, "thrust_norm": 0.35, "sat": True})
        assert read_log(path)["x"][0] == 1 / 3  # flushed: readable while the flight goes on
        w.write_row({"t": 0.2, "x": -2.5e-17})
        with pytest.raises(KeyError):
            w.write_row({"t": 0.3, "bogus": 1.0})
    log = read_log(path)
    assert log.meta == {"mission": "m"}
    assert list(log["t"]) == [0.1, 0.2] and log["x"][1] == -2.5e-17
    assert log["sat"][0] == 1.0 and math.isnan(log["sat"][1]) and math.isnan(log["y"][0])
