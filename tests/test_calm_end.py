"""The calm end (issue 10 item 2): past the horizon the vehicle is braked to rest and held at the final point.

The hold gains are the infinite-horizon game at hover (gameflight.core.hold), pinned to the
algebraic Riccati equation and to the closed form of its vertical channel; then flights past the
horizon end at rest at the final point in the SITL plant and in lockstep against the simulated PX4.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import ROOT
from gameflight.config.mission import load_mission
from gameflight.core import game
from gameflight.core.controller import CommandLimits, GameController
from gameflight.core.hold import HOLD_POSITION_WEIGHT, hold_for_schedule, hover_linearization, solve_hold_game
from gameflight.flight.failsafe import EndReason
from gameflight.planner import plan
from gameflight.services.fly import flight_config
from gameflight.sim.flight import simulate
from support.lockstep import Lockstep

#: the shipped missions whose calm end the suite flies with fly (lockstep), whole: two representatives, each
#: with something for the hold to brake and hold against: viviani_drag (rotor drag and a body-rate bias, the
#: disturbance observer's case) and viviani_px4 (the augmented game: its integral and rate-lag states in the hold).
#: Every shipped mission (figure_eight, helix, waypoints' 20 s course, viviani_thrust's sag, RotorPy's Python plant
#: in its 3 m/s wind, whose aerodynamics left the hold a steady 7 cm downwind until fly's disturbance observer
#: shifted the hold's nominal by the push: docs/robustness.md) is a figure of
#: `python benchmarks/ground_to_ground.py` (section 4; quoted in docs/testing.md)
CALM_END_MISSIONS = ("viviani_drag", "viviani_px4")
MISSIONS = [ROOT / "missions" / f"{name}.yaml" for name in CALM_END_MISSIONS]


@pytest.mark.parametrize("alpha, beta, yaw", [(0.01, math.inf, 0.0), (0.0005, 0.001, 0.0), (0.002, 0.01, 1.2)])
def test_hold_gains_solve_the_are_and_match_the_vertical_closed_form(alpha, beta, yaw):
    g = 9.80665
    x_h, u_h, (a, b) = hover_linearization(np.array([1.0, 2.0, 1.5]), yaw, g)
    w = HOLD_POSITION_WEIGHT
    q_w = np.diag([w] * 3 + [1.0] * 7)
    k, p = solve_hold_game(a, b, x_h[6:10], alpha, beta, q_w)
    s = game.game_weight(alpha, beta)
    # the ARE on the 9 controllable directions: the residual A^T P + P A - s P B B^T P + I vanishes there
    d = np.zeros(10)
    d[6:10] = x_h[6:10]
    proj = np.eye(10) - np.outer(d, d)
    res = a.T @ p + p @ a - s * p @ b @ b.T @ p + q_w
    assert np.max(np.abs(proj @ res @ proj)) < 1e-7 * max(1.0, np.max(np.abs(p)))
    assert np.allclose(k @ d, 0.0)  # no gain along |q|
    # vertical channel: a double integrator, weight w on e_z, 1 on e_vz, 1/s on the input:
    # P_z = [[., sqrt(w r)], [., sqrt(r (1 + 2 sqrt(w r)))]], r = 1/s, K = (1/alpha) B^T P
    r = 1.0 / s
    assert k[0, 2] == pytest.approx(math.sqrt(w * r) / alpha, rel=1e-8)
    assert k[0, 5] == pytest.approx(math.sqrt(r * (1.0 + 2.0 * math.sqrt(w * r))) / alpha, rel=1e-8)
    # the closed loop is stable apart from the uncontrollable |q| direction (eigenvalue 0)
    eig = np.sort(np.linalg.eigvals(a - b @ k).real)
    assert eig[-1] == pytest.approx(0.0, abs=1e-9) and eig[-2] < -2.5  # w_p = 9: the slow pole near -3


def test_the_controller_holds_the_final_point_past_the_horizon():
    mission = load_mission(ROOT / "missions" / "viviani.yaml")
    schedule = plan(mission)
    ctrl = GameController(schedule)
    hold = ctrl.hold
    assert hold is not None and hold.weight_scale == 1.0
    k, x, u = ctrl.nominal(schedule.horizon + 0.5)
    assert np.allclose(x[0:3], schedule.x_nom[-1, 0:3]) and np.allclose(x[3:6], 0.0)
    assert np.allclose(x[6:10], [1.0, 0.0, 0.0, 0.0]) and np.allclose(u, [mission.g, 0.0, 0.0, 0.0])
    k_in, x_in, _ = ctrl.nominal(10.0)
    assert np.allclose(x_in, schedule.at(10.0)[1]) and np.allclose(k_in, schedule.at(10.0)[0])
    # the linear brake from the final reference state clips for less than 0.2 s at the vehicle's limits
    lim = CommandLimits.from_vehicle(mission.vehicle_config, mission.g)
    assert hold_for_schedule(schedule, lim).weight_scale == 1.0


def test_sitl_past_the_horizon_ends_at_rest_at_the_final_point():
    mission = load_mission(ROOT / "missions" / "viviani.yaml")
    schedule = plan(mission)
    r = simulate(mission, schedule, duration=schedule.horizon + 3.0)
    err = np.linalg.norm(r.x[-1, 0:3] - schedule.x_nom[-1, 0:3])
    speed = np.linalg.norm(r.x[-1, 3:6])
    print(f"\nviviani sitl, horizon + 3 s: final error {100 * err:.2f} cm, speed {100 * speed:.2f} cm/s")
    assert err < 0.05 and speed < 0.02
    assert np.allclose(r.x_ref[-1, 0:3], schedule.x_nom[-1, 0:3]) and np.allclose(r.x_ref[-1, 3:6], 0.0)


def _fly_to_the_end(path):
    mission = load_mission(path)
    schedule = plan(mission)
    cfg = flight_config(mission)  # the default hold_s (2 s)
    with Lockstep(mission, schedule, cfg) as ls:
        run = ls.fly(arm=True)
    r = run.result
    t_end = run.t0 + schedule.horizon + cfg.hold_s  # end of the final hold: the handover is asked
    t_true = run.truth_t
    i = int(np.searchsorted(t_true, t_end))
    p_end = run.truth_p[i]
    v_end = (run.truth_p[i] - run.truth_p[i - 20]) / (t_true[i] - t_true[i - 20])
    err = float(np.linalg.norm(p_end - schedule.x_nom[-1, 0:3]))
    speed = float(np.linalg.norm(v_end))
    print(f"\n[{path.name}] {r.reason.value}: final error {100 * err:.2f} cm, speed {100 * speed:.2f} cm/s")
    return r, err, speed


@pytest.mark.slow
@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: getattr(p, "stem", None))
def test_shipped_missions_flown_with_fly_end_completed_at_rest_at_their_end_point(path):
    r, err, speed = _fly_to_the_end(path)
    assert r.reason is EndReason.COMPLETED, r
    assert err < 0.05 and speed < 0.02
