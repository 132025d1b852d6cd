"""The thrust map and the in-flight hover-throttle estimate (issue 9 item 1) and nature's thrust in the simulators
(item 4): closed forms, the in-process sitl, lockstep ``fly`` flights, the failsafe, sitl/fly agreement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import ROOT
from gameflight.config.fly import FlyConfig, HoverEstimatorConfig
from gameflight.config.mission import load_mission
from gameflight.config.sitl import VehicleTruth
from gameflight.config.vehicle_sim import VehicleSimOptions
from gameflight.core.hover_thrust import HoverThrustConfig, HoverThrustEstimator, HoverThrustStatus
from gameflight.core.thrust_map import (
    STATUS_CODES,
    ThrustMap,
    _slope_weights,
    true_hover_throttle,
    vertical_acceleration,
)
from gameflight.flight.failsafe import EndReason, SetpointShaper
from gameflight.planner import plan
from gameflight.services.fly import flight_config
from gameflight.sim.flight import simulate
from gameflight.sim.log import read_log

G = 9.81
MISSION = ROOT / "missions" / "viviani.yaml"


@pytest.fixture(scope="module")
def viviani():
    mission = load_mission(MISSION)
    return mission, plan(mission)


def _sitl(mission, schedule, truth, estimator, **plant):
    sitl = mission.sitl.model_copy(update={"vehicle_truth": truth})
    if plant:
        sitl = sitl.model_copy(update={"plant": sitl.plant.model_copy(update=plant)})
    return simulate(mission, schedule, sitl=sitl, hover_estimator=estimator)


def _window(r, lo=6.0, hi=14.0):
    return (r.t >= lo) & (r.t <= hi)


# --------------------------------------------------------------------------- closed forms


def test_map_is_the_linear_model_and_its_inverse():
    m = ThrustMap(0.35, g=G)
    assert m.throttle_for(G) == pytest.approx(0.35, abs=1e-15)  # hover gives the hover throttle
    assert m.throttle_for(2 * G) == pytest.approx(0.70, abs=1e-15)
    for tau in (0.0, 3.3, G, 17.0):
        assert m.tau_for(m.throttle_for(tau)) == pytest.approx(tau, rel=1e-14)
    assert m.status is None and m.status_code == 0 and m.measure(0.0, np.ones(3), np.zeros(3)) is None
    est = HoverThrustEstimator(0.35, HoverThrustConfig(g=G))
    m2 = ThrustMap(0.35, g=G, estimator=est)
    est.hover_thrust = 0.5  # the map follows its estimator
    assert m2.throttle_for(G) == pytest.approx(0.5) and m2.tau_for(0.5) == pytest.approx(G)
    assert STATUS_CODES[m2.status.value] == m2.status_code


def test_shaper_maps_with_the_estimate():
    mission = load_mission(MISSION)
    tmap = HoverEstimatorConfig().build(0.35, G)
    shaper = SetpointShaper(mission.vehicle_config, None, G, thrust_map=tmap)
    from gameflight.core.state import Command

    assert shaper.shape(Command(tau=G, omega=np.zeros(3))).thrust_norm == pytest.approx(0.35)
    tmap.estimator.hover_thrust = 0.5
    assert shaper.shape(Command(tau=G, omega=np.zeros(3))).thrust_norm == pytest.approx(0.5)
    assert shaper.hover().thrust_norm == pytest.approx(0.5) and shaper.hover_throttle == pytest.approx(0.5)


def test_true_hover_throttle_sags_linearly_and_saturates_at_one():
    assert true_hover_throttle(0.5, 0.004, 10.0) == pytest.approx(0.54)
    assert true_hover_throttle(0.5, 0.004, -3.0) == 0.5  # before the start
    assert true_hover_throttle(0.9, 0.1, 5.0) == 1.0


def test_acceleration_is_the_weighted_mean_of_the_interval_accelerations():
    """LS-line slope of v = sum_j w_j a_j with weights summing to 1, exact for any piecewise-constant a, also on
    irregular samples; for a uniform window the weights are largest at the centre (lag (n-1)/2 samples)."""
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.004, 0.006, 9))
    a = rng.normal(0.0, 3.0, 8)
    v = np.concatenate([[0.7], 0.7 + np.cumsum(a * np.diff(t))])
    w = _slope_weights(t)
    assert w.sum() == pytest.approx(1.0, abs=1e-12)
    assert vertical_acceleration(t, v) == pytest.approx(float(w @ a), abs=1e-9)
    wu = _slope_weights(np.arange(9) * 0.005)
    assert np.argmax(wu) in (3, 4) and wu == pytest.approx(wu[::-1])  # symmetric about the centre
    # centre of mass of the kernel: (n - 1) / 2 samples behind the newest
    mid = (np.arange(8) + 0.5) * 0.005
    assert float(wu @ mid) == pytest.approx(4 * 0.005, abs=1e-12)


def _level_flight(seed: float, h_true: float, steps: int = 800, dt: float = 0.005):
    """Level flight at 1 m, a held throttle per period (hover +- 10 % noise), exact velocities: (map, steps)."""
    est = HoverThrustEstimator(seed, HoverThrustConfig(g=G, ht_noise=0.1))
    m = ThrustMap(seed, g=G, estimator=est, window=9)
    rng = np.random.default_rng(1)
    v, p, q = np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0])
    out = []
    for k in range(steps):
        t = k * dt
        step = m.measure(t, p, v)  # the pose at t, before the throttle of t is sent
        if step is not None:
            out.append(step)
        thr = h_true * (1.0 + 0.1 * rng.standard_normal())
        m.sent(t, thr, q)
        v = v + np.array([0.0, 0.0, G * thr / h_true - G]) * dt
    return m, out


def test_measurement_and_input_are_aligned_so_the_model_holds_exactly():
    """A held throttle per interval, level, the true hover h: the map's (z, T) satisfy z = g T / h - g exactly
    (innovations at the truth are rounding), so the estimator converges to h from a seed 0.15 away and becomes
    valid about 2 s (the hysteresis) after P < 1e-3."""
    _, at_truth = _level_flight(0.5, 0.5)
    assert max(abs(s.innovation) for s in at_truth) < 1e-9
    m, steps = _level_flight(0.35, 0.5)
    assert m.estimator.hover_thrust == pytest.approx(0.5, abs=1e-4)
    assert m.status is HoverThrustStatus.VALID and m.failsafe(4.0) is None
    assert m.time_to_valid_s == pytest.approx(2.0, abs=0.1)
    assert np.abs([s.hover_thrust for s in steps[40:]]).min() > 0.49  # within 0.01 after 0.2 s of estimation


def test_no_measurement_on_the_ground_or_before_a_throttle_was_sent():
    m = HoverEstimatorConfig(min_height_m=0.3).build(0.35, G)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for k in range(20):
        assert m.measure(k * 0.005, np.array([0.0, 0.0, 0.1]), np.zeros(3)) is None  # on the ground
        m.sent(k * 0.005, 0.4, q)
    assert m.measurements == 0
    m2 = HoverEstimatorConfig().build(0.35, G)
    for k in range(20):  # in the air, but nothing sent yet
        assert m2.measure(k * 0.005, np.array([0.0, 0.0, 1.0]), np.zeros(3)) is None


def test_process_noise_default_follows_a_sag_of_0004_where_px4s_lags():
    """Bandwidth beta = sigma |H| / sqrt(R): a ramp r is followed r / beta behind. Synthetic level flight with the
    true hover rising 0.004/s, R at its floor: 0.1/s follows within 0.003, PX4's 0.0036/s lags by > 0.03."""
    lags = {}
    for sigma in (0.1, 0.0036):
        est = HoverThrustEstimator(0.5, HoverThrustConfig(g=G, ht_noise=sigma, thr_range=0.4))
        m = ThrustMap(0.5, g=G, estimator=est)
        v = np.zeros(3)
        q = np.array([1.0, 0.0, 0.0, 0.0])
        dt = 0.005
        for k in range(int(16 / dt)):
            t = k * dt
            m.measure(t, np.array([0, 0, 1.0]), v)
            thr = m.throttle_for(G)  # a hover as the map believes it
            m.sent(t, thr, q)
            v = v + np.array([0.0, 0.0, G * thr / true_hover_throttle(0.5, 0.004, t) - G]) * dt
        lags[sigma] = true_hover_throttle(0.5, 0.004, 16.0) - est.hover_thrust
    r_floor = 1.0
    assert lags[0.1] == pytest.approx(0.004 * math.sqrt(r_floor) / (0.1 * G / 0.56), rel=0.3)
    assert 0.0 < lags[0.1] < 0.003
    assert lags[0.0036] > 0.03


# --------------------------------------------------------------------------- in-process sitl


def test_sitl_without_truth_and_estimator_is_bit_for_bit(viviani):
    mission, schedule = viviani
    r = simulate(mission, schedule)
    assert r.throttle is None
    assert float(r.summary().max_error_m) == 0.0070689500448145445


def test_sitl_exact_map_with_the_estimator_changes_nothing_measurable(viviani):
    mission, schedule = viviani
    r0 = simulate(mission, schedule)
    r1 = _sitl(mission, schedule, None, True)
    assert r1.throttle is not None and r1.throttle.summary["status"] == "valid"
    assert abs(r1.throttle.hover_estimate[-1] - 0.35) < 1e-5
    w = _window(r0)
    assert abs(r1.position_error[w].max() - r0.position_error[w].max()) < 1e-6
    assert np.abs(r1.p - r0.p).max() < 1e-4


def test_sitl_wrong_hover_throttle_flies_low_by_the_linear_models_amount(viviani):
    """True hover 0.5, vehicle file 0.35, no estimator: the plant makes r = 0.35 / 0.5 of the thrust asked.
    Quasi-static, the z error e_z = -(1 - r) tau*(t) / (r |k_z(t)|) (k_z the game's tau-on-z gain): 0.42 m low."""
    mission, schedule = viviani
    r = _sitl(mission, schedule, VehicleTruth(hover_throttle=0.5), False)
    w = _window(r)
    ratio = 0.35 / 0.5
    ez = (r.p - r.p_ref)[:, 2]
    k_z = np.abs(np.array([schedule.at(t)[0][0, 2] for t in r.t[w]]))
    predicted = -(1 - ratio) * r.u_ref[w, 0] / (ratio * k_z)
    print(f"\nmean z error {ez[w].mean():+.4f} m, predicted {predicted.mean():+.4f} m")
    assert ez[w].mean() == pytest.approx(predicted.mean(), rel=0.05)
    assert ez[w].mean() == pytest.approx(-0.4224, abs=0.002)  # the figure (issue 9: "0.43 m too low")
    assert r.throttle.summary["status"] == "off"


def test_sitl_estimator_converges_to_the_truth_and_tracking_recovers(viviani):
    mission, schedule = viviani
    r = _sitl(mission, schedule, VehicleTruth(hover_throttle=0.5), True)
    th = r.throttle
    s = th.summary
    assert s["status"] == "valid" and s["seed"] == 0.35
    near = np.abs(th.hover_estimate - 0.5) < 0.005
    t_conv = r.t[np.argmax(near & np.flip(np.cumprod(np.flip(near)).astype(bool)))]  # within 0.005 from then on
    print(f"\nwithin 0.005 of 0.5 from t = {t_conv:.3f} s; valid after {s['time_to_valid_s']:.2f} s")
    assert t_conv < 1.5
    assert s["time_to_valid_s"] < 2.5
    assert r.position_error[_window(r)].max() < 0.01


def test_sitl_estimate_follows_a_battery_sag(viviani):
    mission, schedule = viviani
    r = _sitl(mission, schedule, VehicleTruth(hover_throttle=0.5, hover_sag_per_s=0.004), True)
    th = r.throttle
    assert th.hover_true[-1] == pytest.approx(0.5 + 0.004 * r.t[-1])
    w = r.t >= 4.0
    lag = th.hover_true[w] - th.hover_estimate[w]
    print(f"\nsag lag over [4, 16] s: max {lag.max():.4f}, final {lag[-1]:.4f}")
    assert np.abs(lag).max() < 0.004
    assert r.position_error[_window(r)].max() < 0.015


# --------------------------------------------------------------------------- fly (lockstep)


def _lockstep(mission, schedule, cfg, options):
    from support.lockstep import Lockstep

    with Lockstep(mission, schedule, cfg, options=options) as ls:
        return ls.fly(arm=True)


#: the lockstep estimate's flight: the first 8 s of the Viviani curve (from the ground, as the mission starts); the
#: estimate is valid within 2.5 s and compared with sitl's over [3, 8] s
ESTIMATE_HORIZON_S = 8.0


@pytest.mark.slow
def test_fly_estimates_the_hover_throttle_and_agrees_with_sitl():
    """Lockstep fly, true hover 0.5 / file 0.35: the estimate converges, is logged (CSV column and summary), and
    matches the in-process sitl's estimate of the same world (the same 8 s of the curve) within 5e-5 from 3 s on."""
    from support.lockstep import short_mission

    mission = short_mission(load_mission(MISSION), ESTIMATE_HORIZON_S, in_the_air=False)
    schedule = plan(mission)
    cfg = flight_config(mission, hold_s=0.0)
    run = _lockstep(mission, schedule, cfg, VehicleSimOptions(true_hover_throttle=0.5))
    res = run.result
    est = res.hover_estimate
    print(f"\nfly: {res.reason.key}, hover estimate {est}")
    assert res.reason is EndReason.COMPLETED, res.detail
    assert est["status"] == "valid" and abs(est["final"] - 0.5) < 1e-3 and est["time_to_valid_s"] < 2.5
    log = read_log(run.log_dir / "flight.csv")
    col = log.columns["hover_throttle_est"]
    assert col[0] == pytest.approx(0.35) and abs(col[-1] - 0.5) < 1e-3
    assert log.columns["hover_status"][-1] == STATUS_CODES["valid"]
    sitl = _sitl(mission, schedule, VehicleTruth(hover_throttle=0.5), True)
    t_fly = log.columns["t"]
    h_sitl = np.interp(t_fly, sitl.t, sitl.throttle.hover_estimate)
    late = t_fly >= 3.0
    diff = np.abs(col[late] - h_sitl[late]).max()
    assert t_fly[-1] >= ESTIMATE_HORIZON_S - 0.01 and sitl.t[-1] >= ESTIMATE_HORIZON_S - 0.01
    print(f"|fly - sitl| hover estimate over [3, {ESTIMATE_HORIZON_S:g}] s: max {diff:.2e}")
    assert diff < 5e-5


@pytest.mark.slow
def test_fly_pinned_estimate_is_a_failsafe_hold(tmp_path):
    """True hover 0.9, seed 0.35, range 0.2 (band [0.15, 0.55]): the estimate pins high, the flight ends in Hold
    with the reason ``hover estimate`` (exit 4), about pinned_s after it pins."""
    path = tmp_path / "hover.yaml"
    path.write_text(
        f"""version: 1
name: hover-air
reference: {{kind: hover, position: [0.0, 0.0, 3.0], duration_s: 8.0}}
game: {{alpha: 0.01}}
vehicle: {ROOT / "configs" / "vehicles" / "quad_690g.yaml"}
sitl: {{initial_state: {{position: [0.0, 0.0, 3.0]}}}}
"""
    )
    mission = load_mission(path)
    cfg = flight_config(mission)
    cfg = FlyConfig.model_validate(
        {**cfg.model_dump(), "hover_estimator": {"thr_range": 0.2}, "max_position_error_m": None}
    )
    run = _lockstep(mission, plan(mission), cfg, VehicleSimOptions(true_hover_throttle=0.9))
    res = run.result
    print(f"\n{res.reason.key}: {res.detail}; flown {res.duration_s:.2f} s")
    assert res.reason is EndReason.HOVER_ESTIMATE and res.reason.failsafe
    assert "pinned high" in res.detail and res.handover_mode == "AUTO.LOITER"
    assert res.hover_estimate["final"] == pytest.approx(0.55)
    assert 1.0 <= res.duration_s < 2.0
    from gameflight.services.fly import FlightSetup, FlyResult

    err = FlyResult(FlightSetup(mission, None, cfg, run.log_dir), res, {}).failsafe_error()
    assert err is not None and err.exit_code == 4 and "hover estimate" in str(err)


# --------------------------------------------------------------------------- nature's options and sections


def test_vehicle_sim_options_take_the_missions_truth_where_left_none():
    truth = VehicleTruth(hover_throttle=0.5, reported_hover_throttle=0.42, hover_sag_per_s=0.004)
    o = VehicleSimOptions().with_truth(truth)
    assert (o.true_hover_throttle, o.reported_hover_throttle, o.hover_sag_per_s) == (0.5, 0.42, 0.004)
    o2 = VehicleSimOptions(true_hover_throttle=0.6, hover_sag_per_s=0.0).with_truth(truth)  # options win
    assert (o2.true_hover_throttle, o2.reported_hover_throttle, o2.hover_sag_per_s) == (0.6, 0.42, 0.0)
    assert VehicleSimOptions().with_truth(None) == VehicleSimOptions()


def test_simulated_vehicle_sags_after_arming_and_reports_the_stale_parameter():
    from gameflight.link.connection import mavlink_module
    from gameflight.vehicle_sim.vehicle import build_vehicle_sim

    mission = load_mission(ROOT / "missions" / "viviani_thrust.yaml")
    mav = mavlink_module().mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    sim = build_vehicle_sim(mission, VehicleSimOptions(), mav)
    phys = sim.physics
    assert sim.params["MPC_THR_HOVER"].value == pytest.approx(0.42)
    assert phys.true_hover_throttle() == 0.5
    phys.step(sim._command, 1.0, armed=False)  # on the ground, disarmed: no sag
    assert phys.true_hover_throttle() == 0.5
    for _ in range(10):
        phys.step(sim._command, 0.5, armed=True)  # 5 s armed
    assert phys.true_hover_throttle() == pytest.approx(0.5 + 0.004 * 5.0)
    assert phys.thrust_to_tau(0.52) == pytest.approx(mission.g, rel=1e-12)  # tau = g throttle / h(t)
    phys.step(sim._command, 0.5, armed=False)  # disarmed: the sag count restarts at the next arming
    assert phys.armed_since_s is None


def test_sitl_honours_the_truth_options_without_mavlink():
    from gameflight.services.sitl import fly_sitl

    # the estimator and the disturbance observer (on with a truth section, as in fly) off: the file's map alone
    out = fly_sitl(
        MISSION,
        true_hover_throttle=0.5,
        hover_estimator=False,
        disturbance_observer=False,
        duration=8.0,
        window=(6.0, 8.0),
    )
    s = out.summary
    assert s["vehicle_truth"]["hover_throttle"] == 0.5 and s["hover_estimate"]["status"] == "off"
    assert s["max_error_m"] > 0.3  # flies low: the option was used
    out2 = fly_sitl(MISSION, true_hover_throttle=0.5, duration=8.0, window=(6.0, 8.0))  # estimator: as fly
    assert out2.summary["hover_estimate"]["status"] == "valid" and out2.summary["max_error_m"] < 0.01
    from gameflight.errors import InputError

    with pytest.raises(InputError, match="--hover-sag"):
        fly_sitl(MISSION, hover_sag_per_s=-1.0)


@pytest.mark.slow
def test_fly_follows_the_sag_of_the_simulated_vehicle_from_its_mission_section():
    """``sitl --mavlink``'s vehicle built from missions/viviani_thrust.yaml alone (true 0.5, MPC_THR_HOVER 0.42,
    sag 0.004/s after arming, 40 ms rate lag): fly's estimate follows the sag within 0.004 and tracks."""
    mission = load_mission(ROOT / "missions" / "viviani_thrust.yaml")
    schedule = plan(mission)
    cfg = flight_config(mission, hold_s=0.0)
    run = _lockstep(mission, schedule, cfg, VehicleSimOptions())
    res = run.result
    log = read_log(run.log_dir / "flight.csv")
    armed_at = next(t for t, text in run.vehicle_events if text.startswith("armed"))
    t_row = log.columns["t_mono"]
    h_true = 0.5 + 0.004 * (t_row - armed_at)
    late = log.columns["t"] >= 4.0
    lag = h_true[late] - log.columns["hover_throttle_est"][late]
    path = mission.build_reference().path
    t_true = run.truth_t - run.t0
    wt = (t_true >= 6.0) & (t_true <= 14.0)
    err = np.linalg.norm(run.truth_p[wt] - path.derivatives(t_true[wt])[0], axis=1).max()
    print(
        f"\n{res.reason.key}; sag lag max {lag.max():.4f}; max error [6, 14] s {100 * err:.2f} cm; {res.hover_estimate}"
    )
    assert res.reason is EndReason.COMPLETED, res.detail
    assert np.abs(lag).max() < 0.004
    assert err < 0.015


def test_failsafe_needs_pinned_for_pinned_s_and_never_converged_after_the_timeout():
    """Pinned: a failsafe only once the estimate sat at its bound ``pinned_s``; never converged: measurements that
    never pass the gate (P stays at P0 > 1e-3) for ``converge_timeout_s`` of estimation."""
    cfg = HoverEstimatorConfig(thr_range=0.2, pinned_s=1.0, converge_timeout_s=3.0)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    m = cfg.build(0.35, G)  # band [0.15, 0.55]; true 0.9
    v = np.zeros(3)
    first_pinned = None
    for k in range(400):
        t = k * 0.005
        step = m.measure(t, np.array([0, 0, 2.0]), v)
        if step is not None and step.status is HoverThrustStatus.PINNED_HIGH and first_pinned is None:
            first_pinned = t
        if first_pinned is not None and t < first_pinned + 0.99:
            assert m.failsafe(t) is None  # a touch of the bound is not yet a failure
        m.sent(t, 0.35, q)
        v = v + np.array([0.0, 0.0, G * 0.35 / 0.9 - G]) * 0.005
    assert first_pinned is not None and m.failsafe(first_pinned + 1.0) is HoverThrustStatus.PINNED_HIGH
    m2 = cfg.build(0.35, G)
    rng = np.random.default_rng(0)
    for k in range(1000):  # 5 s of accelerations far outside the gate: nothing fused
        t = k * 0.005
        m2.measure(t, np.array([0, 0, 2.0]), np.array([0.0, 0.0, 60.0 * rng.choice([-1.0, 1.0])]))
        m2.sent(t, 0.35, q)
    assert m2.estimator.var > 1e-3
    assert m2.failsafe(5.0) is HoverThrustStatus.NEVER_CONVERGED
