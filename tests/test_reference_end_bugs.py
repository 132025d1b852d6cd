"""Issue 10 item 5: three bugs found on held-out missions, each pinned by a test that failed before its fix.

a. ``terminal_hold_s`` on a fast closed curve (no segments) was refused with "segment durations differ
   too much": the brake search ran on to spans whose fit is ill-conditioned and raised.
b. ``yaw: {kind: velocity}`` on a path that reverses stepped the yaw 180 deg in one sample, rate 0.
c. A flight shorter than the score window scored NaN, and ``sitl --json`` printed a bare NaN.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import ROOT, run_gameflight
from gameflight.config.mission import load_mission
from gameflight.core.references.base import Reference
from gameflight.core.references.circle import Circle
from gameflight.core.references.figure_eight import FigureEight
from gameflight.core.references.terminal_hold import with_terminal_hold
from gameflight.core.references.viviani import Viviani
from gameflight.core.references.yaw import VelocityYaw
from gameflight.errors import InputError
from gameflight.planner import plan
from gameflight.sim.metrics import score

VEHICLE = ROOT / "configs" / "vehicles" / "quad_690g.yaml"

# ---------------------------------------------------------------- a. terminal hold on closed curves

CLOSED_CURVES = {
    "figure_eight_6s": FigureEight(center=(0.0, 0.0, 1.5), size_x_m=3.0, size_y_m=2.0, period_s=6.0),
    "figure_eight_4s": FigureEight(center=(0.0, 0.0, 1.5), size_x_m=3.0, size_y_m=2.0, period_s=4.0),
    "circle_3s": Circle(center=(0.0, 0.0, 1.5), radius_m=2.0, period_s=3.0),
    "viviani_fast": Viviani(omega=np.pi / 2, duration=8.0),
}


@pytest.mark.parametrize("name", sorted(CLOSED_CURVES))
def test_terminal_hold_brakes_a_fast_closed_curve_to_rest(name):
    ref = Reference(CLOSED_CURVES[name])
    held = with_terminal_hold(ref, hold_s=2.0)
    t_end = held.reference_end_s
    assert held.brake_s > 0.0 and held.duration == pytest.approx(t_end + held.brake_s + 2.0)
    # continuous with the curve at its end, at rest (all derivatives) from the end of the brake on
    before, after = ref.sample(np.array([t_end])), held.sample(np.array([t_end + 1e-9]))
    for level in ("pos", "vel", "acc", "jerk"):
        assert np.allclose(getattr(before, level), getattr(after, level), atol=1e-5), level
    rest = held.sample(np.linspace(t_end + held.brake_s, held.duration, 50))
    assert np.allclose(rest.vel, 0.0, atol=1e-9) and np.allclose(rest.acc, 0.0, atol=1e-9)
    assert np.allclose(rest.pos, rest.pos[0])


def test_a_figure_eight_mission_with_terminal_hold_plans(tmp_path):
    text = f"""
version: 1
name: fast_eight
reference: {{kind: figure_eight, center: [0.0, 0.0, 1.5], size_x_m: 3.0, size_y_m: 2.0, period_s: 6.0}}
horizon_s: 6.0
terminal_hold_s: 2.0
game: {{alpha: 0.01, beta: .inf}}
vehicle: {VEHICLE}
"""
    path = tmp_path / "fast_eight.yaml"
    path.write_text(text)
    sched = plan(load_mission(path))
    brake = sched.meta["plan"]["brake_s"]
    assert brake > 0.0 and sched.horizon == pytest.approx(6.0 + brake + 2.0, abs=sched.dt)
    assert np.allclose(sched.x_nom[-1, 3:6], 0.0, atol=1e-9)


# ---------------------------------------------------------------- b. velocity yaw through a reversal


def _waypoints_mission(tmp_path, points) -> object:
    wps = ", ".join(f"{{t: {t}, position: [{x}, 0.0, 1.5]}}" for t, x in points)
    text = f"""
version: 1
name: reversal
reference: {{kind: waypoints, waypoints: [{wps}]}}
yaw: {{kind: velocity}}
game: {{alpha: 0.01, beta: .inf}}
vehicle: {VEHICLE}
"""
    path = tmp_path / "reversal.yaml"
    path.write_text(text)
    return path


def test_velocity_yaw_refuses_a_reversal_with_the_time_and_the_reason(tmp_path):
    path = _waypoints_mission(tmp_path, [(0.0, 0.0), (4.0, 2.0), (8.0, 0.0)])
    with pytest.raises(InputError) as info:
        plan(load_mission(path))
    msg = str(info.value)
    assert "t = 3.9" in msg or "t = 4.0" in msg, msg
    assert "180 deg" in msg and "yaw kind given" in msg and "alpha" not in msg, msg


def test_velocity_yaw_reversal_with_four_waypoints_gets_no_alpha_advice(tmp_path):
    path = _waypoints_mission(tmp_path, [(0.0, 0.0), (4.0, 2.0), (8.0, 0.0), (12.0, 2.0)])
    with pytest.raises(InputError) as info:
        plan(load_mission(path))
    msg = str(info.value)
    assert "alpha" not in msg and "stops at t = " in msg and "velocity" in msg, msg


def test_velocity_yaw_along_a_path_that_starts_and_ends_at_rest_is_not_refused():
    # rest to rest along x: slow at both ends (held, no step), never turning at rest
    from gameflight.core.references.waypoints import Waypoints

    path = Waypoints(times_s=(0.0, 3.0, 6.0), positions=((0.0, 0.0, 1.5), (1.0, 0.0, 1.5), (2.0, 0.0, 1.5)))
    ref = Reference(path, VelocityYaw())
    s = ref.sample(np.linspace(0.0, 6.0, 1201))
    assert np.max(np.abs(np.diff(s.yaw))) < 1e-6


# ---------------------------------------------------------------- c. scores with an empty window


def _no_nan(text: str):
    def refuse(token):
        raise ValueError(f"not JSON: {token}")

    return json.loads(text, parse_constant=refuse)


def test_a_short_flight_has_undefined_window_scores_with_a_reason():
    t = np.linspace(0.0, 5.0, 1001)
    p = np.zeros((t.size, 3))
    s = score(t, p, p + 0.01, np.zeros(t.size), np.zeros(t.size), np.zeros((t.size, 4)), np.zeros((t.size, 4)))
    assert s.rms_error_m is None and s.max_error_m is None and s.max_yaw_error_deg is None
    assert "[6, 3] s" in s.window_note and "5.00 s flight" in s.window_note
    assert s.final_error_m == pytest.approx(np.sqrt(3) * 0.01)
    json.dumps(s.as_dict(), allow_nan=False)  # strict JSON
    full = score(
        np.linspace(0, 16, 3201), np.zeros((3201, 3)), np.zeros((3201, 3)), *([np.zeros(3201)] * 2),
        *([np.zeros((3201, 4))] * 2),
    )  # fmt: skip
    assert full.window_note is None and full.rms_error_m == 0.0


@pytest.mark.slow
def test_sitl_json_of_a_short_flight_is_strict_json_with_null():
    proc = run_gameflight("sitl", str(ROOT / "missions" / "viviani.yaml"), "--duration", "5", "--json")
    assert proc.returncode == 0, proc.stderr
    out = _no_nan(proc.stdout)
    assert out["rms_error_m"] is None and out["max_error_m"] is None and out["max_yaw_error_deg"] is None
    assert "holds no part" in out["window_note"]
