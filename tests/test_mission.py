"""Mission files: each kind of bad input gets one message naming its field and line, exit 2, nothing written."""

from __future__ import annotations

import json
import math
import textwrap

import numpy as np
import pytest

from conftest import ROOT, run_gameflight
from gameflight.config.mission import load_mission
from gameflight.errors import MissionError

VEHICLE = (ROOT / "configs" / "vehicles" / "quad_690g.yaml").as_posix()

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
    p.write_text(textwrap.dedent(text)) if isinstance(text, str) else p.write_bytes(text)
    return p


def problems(tmp_path, text):
    with pytest.raises(MissionError) as info:
        load_mission(write(tmp_path, text))
    return info.value.problems


def test_shipped_missions_load():
    for name in ("viviani", "viviani_drag", "viviani_experiment"):
        m = load_mission(ROOT / "missions" / f"{name}.yaml")
        assert m.name == name and m.vehicle_config.mass_kg == pytest.approx(0.69)
    m = load_mission(ROOT / "missions" / "viviani.yaml")
    assert m.game.alpha == 0.01 and math.isinf(m.game.beta) and m.rate_hz == 200.0
    assert m.sitl.initial_state.position == (0.0, 0.0, 0.0)
    assert load_mission(ROOT / "missions" / "viviani_drag.yaml").game.beta == 0.001
    assert load_mission(ROOT / "missions" / "viviani_experiment.yaml").reference.a == 0.75


@pytest.mark.parametrize(
    "change,path,line,message",
    [
        (("  alpha: 0.01", "  alpha: fast"), "game.alpha", 7, "valid number"),
        (("  alpha: 0.01", "  alpha: -1"), "game.alpha", 7, "greater than 0"),
        (("  alpha: 0.01", "  alpha: 0"), "game.alpha", 7, "greater than 0"),
        (("  alpha: 0.01", "  alpha: .nan"), "game.alpha", 7, "finite"),
        (("  beta: .inf", "  beta: .nan"), "game.beta", 8, "(got nan)"),
        (("  beta: .inf", "  beta: -0.5"), "game.beta", 8, "greater than 0"),
        (("  a: 1.0", "  a: 1.0\n  colour: red"), "reference.colour", 6, "unknown key"),
        (("version: 1", "version: 2"), "version", 1, "Input should be 1"),
        (("  kind: viviani", "  kind: spiral"), "reference.kind", 4, "unknown kind 'spiral'"),
        (("name: unit\n", ""), "name", None, "missing"),
        (("version: 1", "version: 1\nrate_hz: 5000"), "rate_hz", 2, "less than or equal to 1000"),
    ],
)
def test_each_bad_field_is_named_with_its_line(tmp_path, change, path, line, message):
    text = GOOD.replace(*change)
    probs = problems(tmp_path, text)
    assert len(probs) == 1, probs
    p = probs[0]
    assert p.path == path and message in p.message
    if line is not None:
        assert p.line == line


def test_several_problems_are_all_reported(tmp_path):
    text = GOOD.replace("  alpha: 0.01", "  alpha: -1").replace("  a: 1.0", "  a: 1.0\n  colour: red")
    probs = problems(tmp_path, text)
    assert {p.path for p in probs} == {"game.alpha", "reference.colour"}


def test_waypoint_times_out_of_order(tmp_path):
    text = GOOD.replace(
        "  kind: viviani\n  a: 1.0\n",
        "  kind: waypoints\n  waypoints:\n    - {t: 0, position: [0, 0, 1]}\n"
        "    - {t: 3, position: [1, 0, 1]}\n    - {t: 2, position: [2, 0, 1]}\n",
    )
    (p,) = problems(tmp_path, text)
    assert p.path == "reference.waypoints" and "waypoints[2].t = 2.0 s is not after waypoints[1].t = 3.0 s" in p.message
    assert p.line == 5


def test_unknown_vehicle_file(tmp_path):
    (p,) = problems(tmp_path, GOOD.replace(VEHICLE, "no_such_vehicle"))
    assert p.path == "vehicle" and "not found" in p.message and p.line == 9


def test_bad_vehicle_file_is_reported_in_that_file(tmp_path):
    v = write(tmp_path, "version: 1\nname: v\nmass_kg: 1\nthrust: {hover_throttle: 1.5}\n", "v.yaml")
    with pytest.raises(MissionError) as info:
        load_mission(write(tmp_path, GOOD.replace(VEHICLE, v.as_posix())))
    (p,) = info.value.problems
    assert p.file == str(v) and p.path == "thrust.hover_throttle" and p.line == 4


def test_non_utf8_bytes(tmp_path):
    (p,) = problems(tmp_path, GOOD.encode() + b"# caf\xe9\n")
    assert "not UTF-8" in p.message and p.line == 10


def test_yaml_bomb_is_refused_quickly(tmp_path):
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n"
    for _i, (prev, cur) in enumerate(zip("abcdefgh", "bcdefghi")):
        bomb += f"{cur}: &{cur} [*{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}]\n"
    (p,) = problems(tmp_path, bomb)
    assert "YAML bomb" in p.message


def test_syntax_error_has_its_line(tmp_path):
    (p,) = problems(tmp_path, GOOD.replace("  alpha: 0.01", "  alpha: [0.01"))
    assert "YAML syntax error" in p.message and p.line is not None and p.line >= 7


@pytest.mark.parametrize("text", ["", "- just\n- a list\n", "42\n"])
def test_not_a_mapping(tmp_path, text):
    (p,) = problems(tmp_path, text)
    assert "empty" in p.message or "mapping" in p.message


def test_cli_bad_mission_exits_2_without_traceback_or_output(tmp_path):
    m = write(tmp_path, GOOD.replace("  alpha: 0.01", "  alpha: -1"))
    out = tmp_path / "out.npz"
    res = run_gameflight("plan", m, "-o", out)
    assert res.returncode == 2
    assert "Traceback" not in res.stderr + res.stdout
    assert "game.alpha" in res.stderr and f"{m}:7" in res.stderr
    assert list(tmp_path.iterdir()) == [m]


def test_cli_missing_file_exits_2(tmp_path):
    res = run_gameflight("plan", tmp_path / "nope.yaml")
    assert res.returncode == 2 and "not found" in res.stderr and "Traceback" not in res.stderr


def test_cli_infeasible_reference_is_refused(tmp_path):
    """A Viviani curve 4x faster needs more body rate than the vehicle's limit: refused with the time."""
    m = write(tmp_path, GOOD.replace("  a: 1.0", "  a: 1.0\n  period_s: 4.0"))
    res = run_gameflight("plan", m, "-o", tmp_path / "o.npz")
    assert res.returncode == 2, res.stderr
    assert "reference refused at t =" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o.npz").exists()


def test_cli_escape_is_refused(tmp_path):
    m = write(tmp_path, GOOD.replace("  alpha: 0.01", "  alpha: 1.0").replace("  beta: .inf", "  beta: 0.1"))
    res = run_gameflight("plan", m, "-o", tmp_path / "o.npz")
    assert res.returncode == 2
    assert "no saddle point for alpha = 1, beta = 0.1" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o.npz").exists()


def test_cli_plan_json_and_schedule(tmp_path):
    out = tmp_path / "v.npz"
    res = run_gameflight("plan", ROOT / "missions" / "viviani.yaml", "-o", out, "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["samples"] == 3201 and summary["horizon_s"] == 16.0 and summary["beta"] == "inf"
    assert 9.6 < summary["tau_min_m_s2"] < summary["tau_max_m_s2"] < 10.0
    with np.load(out) as data:
        assert data["K"].shape == (3201, 4, 10)
        meta = json.loads(str(data["meta"][()]))
    assert meta["mission"] == "viviani" and len(meta["mission_sha256"]) == 64


def test_cli_plan_table_and_plot(tmp_path):
    png = tmp_path / "g.png"
    res = run_gameflight("plan", ROOT / "missions" / "viviani_drag.yaml", "-o", tmp_path / "d.npz", "--plot", png)
    assert res.returncode == 0, res.stderr
    assert "alpha = 0.0005, beta = 0.001" in res.stdout and "solvable for every horizon" in res.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_plan_margin_reports_the_solvability_limit(tmp_path):
    """--margin bisects for the smallest solvable beta; a short hover horizon leaves room below alpha."""
    m = write(
        tmp_path,
        GOOD.replace("  kind: viviani\n  a: 1.0\n", "  kind: hover\n  position: [0, 0, 1]\n  duration_s: 0.25\n")
        .replace("  alpha: 0.01", "  alpha: 1.0")
        .replace("  beta: .inf", "  beta: 2.0"),
    )
    res = run_gameflight("plan", m, "-o", tmp_path / "h.npz", "--json", "--margin")
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    # the escape on this hover takes ~0.34 s at beta = 0.1 (tests/test_game.py), so on 0.25 s beta can go lower
    assert 0.0 < s["beta_min"] < 0.1
    assert s["beta_over_beta_min"] == pytest.approx(2.0 / s["beta_min"])


@pytest.mark.parametrize("path", sorted((ROOT / "missions").glob("*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_mission_plans_within_its_vehicle_limits(path):
    """Each example a user may copy loads, passes the feasibility checks and gives finite gains."""
    from gameflight.planner import plan

    m = load_mission(path)
    sched = plan(m)
    assert np.all(np.isfinite(sched.K)) and sched.horizon >= m.build_reference().duration - 1e-9
    assert sched.meta["mission"] == m.name
