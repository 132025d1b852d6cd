"""Sweeps in real worker processes, the sitl/sweep commands as real processes, and the baselines."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gameflight.config.mission import load_mission
from gameflight.core.baselines import attitude_from_force
from gameflight.planner import plan
from gameflight.sim.flight import simulate
from gameflight.sim.log import read_log, score_log
from gameflight.sim.sweep import SweepSpec, run_sweep, write_sweep_csv
from gameflight.sim.world import make_controller

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "viviani.yaml"


def run_cli(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "gameflight.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def test_parallel_sweep_equals_serial_flights_and_refuses_escapes(tmp_path):
    spec = SweepSpec(mission_path=str(MISSION), alphas=(0.01, 1.0), betas=(math.inf, 0.5), seeds=(0,))
    rows = run_sweep(spec, workers=2)
    assert [(r["alpha"], r["beta"]) for r in rows] == [(0.01, 0.5), (0.01, math.inf), (1.0, 0.5), (1.0, math.inf)]
    by = {(r["alpha"], r["beta"]): r for r in rows}
    # beta < alpha = 1: the Riccati solution escapes on this horizon (the planner refuses it)
    assert by[(1.0, 0.5)]["status"] == "no saddle point"
    assert by[(0.01, 0.5)]["status"] == "ok"
    # a worker's figures equal a flight flown here
    m = load_mission(MISSION)
    here = simulate(m, plan(m)).summary()
    assert by[(0.01, math.inf)]["ise_m2s"] == here.ise_m2s
    assert by[(0.01, math.inf)]["max_error_m"] == here.max_error_m
    # Fig. 5: lower alpha tracks tighter (smaller ISE) for more effort
    assert by[(0.01, math.inf)]["ise_m2s"] < by[(1.0, math.inf)]["ise_m2s"]
    assert by[(0.01, math.inf)]["effort"] > by[(1.0, math.inf)]["effort"]
    path = write_sweep_csv(rows, tmp_path / "s.csv")
    back = list(csv.DictReader(path.open()))
    assert float(back[1]["beta"]) == math.inf and float(back[1]["ise_m2s"]) == here.ise_m2s


def test_sitl_cli_json_log_and_plot(tmp_path):
    log, png = tmp_path / "f.csv", tmp_path / "f.png"
    r = run_cli("sitl", str(MISSION), "--json", "--log", str(log), "--plot", str(png), "--window", "6", "14")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["max_error_m"] < 0.01 and out["window_s"] == [6.0, 14.0]
    assert png.stat().st_size > 10_000
    s = score_log(read_log(log), window=(6.0, 14.0))
    assert s.max_error_m == out["max_error_m"] and s.ise_m2s == out["ise_m2s"]


def test_sitl_cli_bad_input_exit_2_without_traceback():
    r = run_cli("sitl", str(MISSION), "--disturbance", "hurricane")
    assert r.returncode == 2
    assert "unknown disturbance 'hurricane'" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("sitl", str(MISSION), "--alpha", "-1")
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_sweep_cli_writes_csv_and_figures(tmp_path):
    r = run_cli("sweep", str(MISSION), "--alpha", "0.01,1", "--beta", "inf,2", "--workers", "2", "-o", str(tmp_path))
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader((tmp_path / "sweep.csv").open()))
    assert len(rows) == 4 and all(row["status"] == "ok" for row in rows)
    assert (tmp_path / "pareto.png").stat().st_size > 5_000
    assert (tmp_path / "alpha_beta.png").stat().st_size > 5_000


def test_attitude_from_force_points_z_along_force_with_heading():
    f = np.array([1.0, -2.0, 9.0])
    r = attitude_from_force(f, 0.7)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(r[:, 2], f / np.linalg.norm(f), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    # x_B lies in the vertical plane of the heading (orthogonal to y_C)
    assert r[:, 0] @ np.array([-np.sin(0.7), np.cos(0.7), 0.0]) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("name, bound_cm", [("geometric", 1.0), ("cascade", 20.0)])
def test_baselines_fly_the_same_plant(name, bound_cm):
    m = load_mission(MISSION)
    s = plan(m)
    r = simulate(m, s, make_controller(name, s, m))
    assert r.meta["controller"] == name
    assert r.summary(window=(6.0, 14.0)).max_error_m < bound_cm / 100
