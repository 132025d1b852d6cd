"""The command services return result objects and report progress through callbacks; the CLI
renders them (tables, JSON); Mission.with_game overrides the game like the file would."""

from __future__ import annotations

import json
import math

import pytest
from rich.console import Console

from conftest import ROOT, run_gameflight
from gameflight.cli.render import render_plan, render_sitl, render_sweep
from gameflight.config.mission import GameSpec, load_mission
from gameflight.core.schedule import Schedule
from gameflight.errors import InputError, MissionError
from gameflight.services.plan import PlanOutcome, plan_mission
from gameflight.services.sitl import SitlOutcome, fly_sitl
from gameflight.services.sweep import SweepOutcome, sweep_mission
from gameflight.sim.log import read_log, score_log

MISSION = ROOT / "missions" / "viviani.yaml"


def test_with_game_overrides_alpha_or_beta_and_validates_like_the_file():
    m = load_mission(MISSION)
    assert m.with_game() is m
    m2 = m.with_game(beta=2.0)
    assert m2.game == GameSpec(alpha=m.game.alpha, beta=2.0) and m.game.beta == math.inf
    assert m2.reference == m.reference and m2.source_sha256 == m.source_sha256
    with pytest.raises(MissionError) as exc:
        m.with_game(alpha=-1.0)
    (problem,) = exc.value.problems
    assert problem.path == "game.alpha"
    assert problem.message == "Input should be greater than 0 (alpha = -1.0, beta = inf)"


def test_plan_mission_saves_the_schedule_and_returns_its_summary(tmp_path, capsys):
    out = tmp_path / "v.npz"
    said = []
    outcome = plan_mission(MISSION, output=out, on_progress=lambda stage, f: said.append((stage, f)))
    # issue 21: a long mission's plan says how far it is: the Riccati solve's share of the horizon, chunk by chunk
    # (1024 steps: viviani's 3200 in four), then the check flight
    solving = [f for stage, f in said if stage == "solving"]
    assert len(solving) == 4 and solving == sorted(solving) and solving[-1] == 1.0 and solving[0] > 0
    assert said[-1] == ("checking", 0.0)
    assert isinstance(outcome, PlanOutcome) and outcome.schedule_path == out and outcome.plot_path is None
    back = Schedule.load(out)
    assert back.horizon == outcome.schedule.horizon == outcome.summary["horizon_s"]
    assert outcome.summary["schedule_file"] == str(out) and outcome.summary["mission"] == "viviani"
    render_plan(outcome, Console(), json_out=True)
    assert json.loads(capsys.readouterr().out) == json.loads(json.dumps(outcome.summary))
    with pytest.raises(InputError, match="--output .*must end in .npz"):
        plan_mission(MISSION, output=tmp_path / "v.txt")


def test_fly_sitl_reports_progress_from_zero_and_returns_the_flight(tmp_path, capsys):
    calls = []
    log = tmp_path / "f.csv"
    outcome = fly_sitl(
        MISSION, duration=3.0, window=(1.0, 3.0), log=log, on_progress=lambda t, total: calls.append((t, total))
    )
    assert isinstance(outcome, SitlOutcome) and outcome.log_path == log
    assert calls[0] == (0.0, 3.0) and calls[-1] == (3.0, 3.0) and len(calls) >= 4
    s = outcome.result.summary(window=(1.0, 3.0))
    assert outcome.summary["max_error_m"] == s.max_error_m and outcome.summary["duration_s"] == 3.0
    assert score_log(read_log(log)).ise_m2s == s.ise_m2s
    render_sitl(outcome, Console(), json_out=True)
    assert json.loads(capsys.readouterr().out)["ise_m2s"] == s.ise_m2s
    with pytest.raises(InputError, match=r"^--alpha/--beta: Input should be greater than 0 \(alpha = -1.0"):
        fly_sitl(MISSION, alpha=-1.0)
    with pytest.raises(InputError, match="--schedule flies a planned schedule"):
        fly_sitl(MISSION, alpha=1.0, schedule=tmp_path / "none.npz")


def test_sweep_mission_reports_progress_and_returns_rows_and_files(tmp_path, capsys):
    calls = []
    outcome = sweep_mission(
        MISSION,
        alphas=[0.01, 1.0],
        betas=[math.inf],
        output=tmp_path,
        workers=1,
        on_progress=lambda done, total: calls.append((done, total)),
    )
    assert isinstance(outcome, SweepOutcome)
    assert calls == [(0, 2), (1, 2), (2, 2)]
    assert [r["alpha"] for r in outcome.rows] == [0.01, 1.0] and len(outcome.ok_rows) == 2
    assert outcome.csv_path == tmp_path / "sweep.csv" and outcome.csv_path.exists()
    assert all(f.exists() for f in outcome.figures) and outcome.figures
    render_sweep(outcome, Console(width=160))
    text = capsys.readouterr().out
    assert "gameflight sweep: viviani (2 of 2 flights flown)" in text and f"CSV: {outcome.csv_path}" in text
    render_sweep(outcome, Console(), json_out=True)
    printed = json.loads(capsys.readouterr().out)
    assert printed["flights"] == 2 and printed["refused"] == 0 and len(printed["rows"]) == 2


def test_plan_and_sitl_commands_draw_their_tables(tmp_path):
    r = run_gameflight("plan", MISSION, "-o", tmp_path / "v.npz")
    assert r.returncode == 0, r.stderr
    assert "gameflight plan: viviani" in r.stdout and "schedule file" in r.stdout
    assert str(tmp_path / "v.npz") in r.stdout
    r = run_gameflight("sitl", MISSION, "--schedule", tmp_path / "v.npz", "--duration", "8")
    assert r.returncode == 0, r.stderr
    assert "gameflight sitl: viviani" in r.stdout and "position error [6, 6] s" in r.stdout
    r = run_gameflight("sitl", MISSION, "--schedule", tmp_path / "v.npz", "--alpha", "1")
    assert r.returncode == 2 and "--schedule flies a planned schedule" in r.stderr and r.stdout == ""
