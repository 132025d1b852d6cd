"""Limits: references the vehicle cannot fly are refused by ``gameflight plan``; in flight, saturation is counted.

The body-rate refusal (a Viviani curve 4x faster) is pinned in
tests/test_mission.py::test_cli_infeasible_reference_is_refused. Here the
thrust band and free fall, from the real CLI, each with the limit computed
independently from the vehicle file (quad_690g: hover throttle 0.35,
throttle 0.05..0.95, feasibility margin 0.8).
"""

from __future__ import annotations

import math

import pytest
import yaml

from conftest import ROOT, run_gameflight

VEHICLE = (ROOT / "configs" / "vehicles" / "quad_690g.yaml").as_posix()
G = 9.80665


def _mission(tmp_path, reference: dict):
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"version": 1, "name": "lim", "reference": reference, "game": {"alpha": 0.01}, "vehicle": VEHICLE}))
    return path


def test_plan_refuses_a_reference_beyond_the_thrust_band(tmp_path):
    """20 m sideways in 2 s, rest to rest: the nominal thrust leaves the usable band (80 % of 0.05..0.95 throttle)."""
    m = _mission(tmp_path, {"kind": "line", "start": [0, 0, 1], "end": [20, 0, 1], "duration_s": 2.0})
    res = run_gameflight("plan", m, "-o", tmp_path / "o.npz")
    assert res.returncode == 2, res.stdout + res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "o.npz").exists()
    lo, hi = 0.05 * G / 0.35, 0.95 * G / 0.35  # throttle limits through the linear thrust model
    mid, half = (lo + hi) / 2, 0.8 * (hi - lo) / 2
    assert "reference refused at t =" in res.stderr
    assert f"[{mid - half:.2f}, {mid + half:.2f}] m/s^2" in res.stderr  # the band, from the vehicle file


def test_plan_accepts_the_same_line_flown_slower(tmp_path):
    m = _mission(tmp_path, {"kind": "line", "start": [0, 0, 1], "end": [20, 0, 1], "duration_s": 8.0})
    res = run_gameflight("plan", m, "-o", tmp_path / "o.npz", "--json")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "o.npz").exists()


def test_plan_refuses_free_fall(tmp_path):
    """A 10 m drop in 2 s asks for an acceleration near -g, where the thrust direction (the attitude) is undefined."""
    m = _mission(tmp_path, {"kind": "line", "start": [0, 0, 11], "end": [0, 0, 1], "duration_s": 2.0})
    res = run_gameflight("plan", m, "-o", tmp_path / "o.npz")
    assert res.returncode == 2 and "free fall" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o.npz").exists()
