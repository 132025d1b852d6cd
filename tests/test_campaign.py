"""Monte Carlo campaigns: the file's validation through the real CLI, the draws pinned, each world laid over
the sitl section, rows reproducible alone and independent of batching, a resume after a real kill."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import signal
import subprocess
import time
import zlib

import numpy as np
import pytest
import yaml
from rich.console import Console

from conftest import gameflight_cmd, run_gameflight
from gameflight.cli.render import campaign_progress, render_campaign
from gameflight.config.campaign import QUANTITY_BY_KEY, draw_world, flight_seed, flight_sitl, load_campaign
from gameflight.core import distributions as dist
from gameflight.core.quat import quat_conj, quat_mul
from gameflight.services.campaign import reproduce_flight, run_campaign
from gameflight.sim.metrics import hover_failsafe_time, too_far_time, wilson_interval
from support.campaign_files import ROOT, UNCERTAIN, write_campaign, write_mission


# ---- distributions and draws ------------------------------------------------------------------------
def test_distribution_moments():
    n = 40_000
    rng = np.random.default_rng(1)
    u = np.array([dist.Uniform(-1.0, 3.0).sample(rng) for _ in range(n)])
    assert abs(u.mean() - 1.0) < 4 * (4 / math.sqrt(12)) / math.sqrt(n) and u.min() >= -1.0 and u.max() < 3.0
    x = np.array([dist.Normal(0.5, 0.2).sample(rng) for _ in range(n)])
    assert abs(x.mean() - 0.5) < 4 * 0.2 / math.sqrt(n) and abs(x.std() - 0.2) < 0.005
    c = np.array([dist.Normal(0.0, 1.0, low=0.0).sample(rng) for _ in range(n)])
    assert c.min() == 0.0 and abs(np.mean(c == 0.0) - 0.5) < 0.01  # clipped: half the mass on the bound
    lu = np.array([dist.LogUniform(0.01, 1.0).sample(rng) for _ in range(n)])
    assert abs(np.log(lu).mean() - 0.5 * (math.log(0.01) + math.log(1.0))) < 0.03 and lu.min() >= 0.01
    ch = np.array([dist.Choice((1.0, 2.0, 5.0), (1.0, 1.0, 2.0)).sample(rng) for _ in range(n)])
    assert abs(np.mean(ch == 5.0) - 0.5) < 0.01 and abs(np.mean(ch == 1.0) - 0.25) < 0.01
    assert dist.Fixed(2.5).sample(rng) == 2.5 and dist.Normal(0, 1, -1, 2).support == (-1, 2)


def test_world_draws_are_pinned_to_seed_index_and_quantity(tmp_path):
    campaign = load_campaign(write_campaign(tmp_path, seed=123))
    for i in (0, 5, 999_999):
        world = draw_world(campaign, i)
        # an independent derivation: one stream per (master seed, flight index, CRC-32 of the key)
        rng = np.random.default_rng(np.random.SeedSequence([123, i, zlib.crc32(b"drag_xy_per_s")]))
        assert world["drag_xy_per_s"] == rng.uniform(0.0, 0.6)
        rng = np.random.default_rng(np.random.SeedSequence([123, i, zlib.crc32(b"hover_throttle_error")]))
        assert world["hover_throttle_error"] == min(max(rng.normal(0.0, 0.05), -0.15), 0.15)
        assert world["drag_z_per_s"] == 0.2
        assert flight_seed(123, i) == int(np.random.SeedSequence([123, i]).generate_state(1)[0])
    # the numbers themselves, so that a change of derivation cannot pass unnoticed
    assert draw_world(campaign, 0)["wind_speed_m_s"] == 1.6322387021612754
    assert flight_seed(123, 0) == 693650678
    # a quantity's draws do not move when another is added or removed
    fewer = {k: v for k, v in UNCERTAIN.items() if k != "mass_error"}
    smaller = load_campaign(write_campaign(tmp_path, seed=123, uncertain=fewer, name="fewer"))
    assert draw_world(smaller, 5)["drag_xy_per_s"] == draw_world(campaign, 5)["drag_xy_per_s"]


def test_a_world_laid_over_the_sitl_section(tmp_path):
    campaign = load_campaign(write_campaign(tmp_path, extra={"duration_s": 3.0}))
    mission = campaign.mission_configs[0]
    for i in range(4):
        world, sitl = flight_sitl(campaign, mission, i)
        assert sitl.seed == flight_seed(campaign.seed, i) and sitl.duration_s == 3.0
        h = 0.35 * (1 + world["hover_throttle_error"]) * (1 + world["mass_error"])  # quad_690g: 0.35
        assert sitl.vehicle_truth.hover_throttle == pytest.approx(h, rel=1e-12)
        assert sitl.vehicle_truth.hover_sag_per_s == world["hover_sag_per_s"]
        assert sitl.plant.rate_time_constant_s == world["rate_time_constant_s"]
        d = sitl.disturbance_config()
        assert d.drag.d_per_s == (world["drag_xy_per_s"], world["drag_xy_per_s"], 0.2)
        heading = math.radians(world["wind_direction_deg"])
        v = np.array(d.wind.velocity_m_s)
        np.testing.assert_allclose(v, world["wind_speed_m_s"] * np.array([math.cos(heading), math.sin(heading), 0]))
        assert (d.wind.gusts.rms_m_s if d.wind.gusts else 0.0) == world["gust_rms_m_s"]
        p = np.array(sitl.initial_state.position)
        assert np.linalg.norm(p) == pytest.approx(world["initial_position_error_m"]) and p[2] >= 0.0
        q = np.array(sitl.initial_state.quaternion)
        dq = quat_mul(quat_conj(np.array([1.0, 0, 0, 0])), q)
        assert math.degrees(2 * math.acos(min(1.0, abs(dq[0])))) == pytest.approx(world["initial_attitude_error_deg"])
        # the rest of the section is the mission's
        assert sitl.sensors == mission.sitl.sensors and sitl.metrics == mission.sitl.metrics


def test_outcome_helpers_closed_forms():
    t = np.arange(6.0)
    assert too_far_time(t, np.array([2.5, 1.0, 1.2, 1.6, 0.5, 3.0]), 1.5) == 3.0  # armed at t = 1
    assert too_far_time(t, np.array([2.5, 2.0, 3.0, 4.0, 5.0, 6.0]), 1.5) is None  # never armed
    assert too_far_time(t, np.array([2.5, 1.0, 9.0, 9.0, 9.0, 9.0]), None) is None  # the limit is off
    status = ["converging", "pinned_high", "pinned_high", "valid", "pinned_low", "pinned_low"]
    assert hover_failsafe_time(t, status, 1.0) == 2.0
    assert hover_failsafe_time(t, status, 1.5) is None
    assert hover_failsafe_time(t, ["converging", "never_converged"], 9.0) == 1.0
    # Wilson at k = 0 and k = n (closed forms: [0, z^2 / (n + z^2)] and its mirror)
    z = 1.959964
    assert wilson_interval(0, 10) == pytest.approx((0.0, z * z / (10 + z * z)))
    assert wilson_interval(10, 10) == pytest.approx((10 / (10 + z * z), 1.0))
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)


# ---- the file refused: field, line, exit 2, nothing written ---------------------------------------------
def _bad(tmp_path, text: str):
    write_mission(tmp_path)
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    out = tmp_path / "out"
    r = run_gameflight("campaign", path, "-o", out)
    assert r.returncode == 2, r.stdout + r.stderr
    assert not out.exists()
    assert "Traceback" not in r.stderr
    return " ".join(r.stderr.split())


HEAD = "version: 1\nname: bad\nmissions: [short.yaml]\nflights: 3\nseed: 1\n"


def test_validation_errors_name_field_and_line(tmp_path):
    # every schema fault of one file in one message (one real process), each at its field and line
    err = _bad(
        tmp_path,
        HEAD
        + "controllers: [game, lqr]\n"  # 6
        + "uncertain:\n"
        + "  mass_error: {kind: gaussian, std: 1}\n"  # 8
        + "  latency_s: {kind: normal, std: -1}\n"  # 9
        + "  pose_noise_m: {kind: normal, std: 0.1}\n"  # 10
        + "  wind_speed_mps: 3\n"  # 11
        + "  drag_z_per_s: {kind: uniform, low: 1, high: 0.5}\n",  # 12
    )
    for field, line, words in [
        ("controllers[1]", 6, "game_all"),
        ("uncertain.mass_error.kind", 8, "unknown kind"),
        ("uncertain.latency_s.std", 9, "greater than 0"),
        ("uncertain.pose_noise_m", 10, "give a normal its low and high"),
        ("uncertain.wind_speed_mps", 11, "unknown key"),
        ("uncertain.drag_z_per_s", 12, "must be below high"),
    ]:
        assert f"bad.yaml:{line}: {field}:" in err, (field, err)
        assert words in err.split(f"bad.yaml:{line}: {field}:")[1].split("bad.yaml:")[0], (field, err)


def test_duplicate_keys_and_what_only_the_mission_tells(tmp_path):
    err = _bad(tmp_path, HEAD + "seed: 2\n")
    assert "bad.yaml:6: seed: key 'seed' given twice in the campaign file (lines 5 and 6)" in err
    err = _bad(
        tmp_path,
        HEAD + "uncertain:\n  wind_speed_m_s: 2\n  hover_throttle_error: {kind: uniform, low: 0, high: 2}\n",
    )
    assert "bad.yaml:7: uncertain.wind_speed_m_s: the wind acts through the rotor drag only" in err
    assert "bad.yaml:8: uncertain.hover_throttle_error: with short's hover throttle 0.35" in err
    assert "cannot hover" in err


def test_missing_mission_and_existing_output_are_refused(tmp_path):
    err = _bad(tmp_path, HEAD.replace("short.yaml", "nowhere.yaml"))
    assert "bad.yaml:3: missions[0]: mission file not found" in err
    path = write_campaign(tmp_path, flights=1, controllers=("game",))
    out = tmp_path / "out"
    out.mkdir()
    (out / "flights.csv").write_text("flight\n0\n")
    r = run_gameflight("campaign", path, "-o", out)
    assert r.returncode == 2 and "--resume" in r.stderr
    assert (out / "flights.csv").read_text() == "flight\n0\n"


# ---- rows: independent of batching and workers, reproducible alone -----------------------------------------
def test_rows_do_not_depend_on_batch_size_or_workers_and_each_flies_alone(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = write_campaign(tmp_path, flights=5, controllers=("game", "game_all", "cascade"))
    one = run_campaign(path, output=tmp_path / "a", workers=1, batch_size=1, figures=False)
    two = run_campaign(path, output=tmp_path / "b", workers=2, batch_size=3, figures=True)
    assert one.csv_path.read_bytes() == two.csv_path.read_bytes()
    assert {f.name for f in two.figures} == {"error_cdf.png", "error_vs_parameters.png", "outcomes.png"}
    rows = list(csv.DictReader(one.csv_path.open()))
    assert [(r["controller"], int(r["flight"])) for r in rows] == [
        (c, i) for c in ("game", "game_all", "cascade") for i in range(5)
    ]
    # the same world for every controller (common random numbers)
    assert rows[0]["drag_xy_per_s"] == rows[5]["drag_xy_per_s"] == rows[10]["drag_xy_per_s"]
    # the first worlds of a larger campaign are the same rows (flights is not part of the hash)
    more = run_campaign(path, output=tmp_path / "a", workers=1, flights=6, resume=True, figures=False)
    assert more.flown == 3 and more.skipped == 15
    rows6 = list(csv.DictReader(more.csv_path.open()))
    assert [r for r in rows6 if int(r["flight"]) < 5] == rows
    # one flight alone, in this process and through the real sitl command: its row, to the last bit
    alone = reproduce_flight(path, tmp_path / "short.yaml", flight=3, controller="game_all")
    row = next(r for r in rows if r["controller"] == "game_all" and r["flight"] == "3")
    for k, v in alone.row.items():
        assert row[k] == ("" if v is None else (repr(v) if isinstance(v, float) else str(v))), k
    worst = two.as_dict()["controllers_summary"][1]["worst"][0]
    assert worst["command"].startswith("gameflight sitl short.yaml --from-campaign test_campaign.yaml --flight ")
    r = run_gameflight(*worst["command"].split()[1:], "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    printed = json.loads(r.stdout)
    row = next(x for x in rows if x["controller"] == "game_all" and int(x["flight"]) == worst["flight"])
    assert printed["max_error_m"] == float(row["max_error_m"]) and printed["outcome"] == row["outcome"]
    assert printed["seed"] == int(row["seed"])
    r = run_gameflight("sitl", "short.yaml", "--from-campaign", path, "--flight", "1", "--seed", "3", cwd=tmp_path)
    assert r.returncode == 2 and "--seed" in r.stderr


def test_summary_statistics_from_the_rows_progress_and_rendering(tmp_path):
    path = write_campaign(tmp_path, flights=8, controllers=("game_all",), batch_size=3)
    calls = []
    out = run_campaign(
        path, output=tmp_path / "o", workers=1, figures=False, on_progress=lambda d, t: calls.append((d, t))
    )
    assert calls == [(0, 8), (3, 8), (6, 8), (8, 8)]
    text = io.StringIO()
    render_campaign(out, Console(file=text, width=200))
    shown = text.getvalue()
    assert "game_all" in shown and "success, 95 % CI" in shown and "--from-campaign" in shown
    bar = io.StringIO()
    with campaign_progress(Console(file=bar, width=120, force_terminal=True), "x") as on_progress:
        for k in range(4):
            on_progress(k, 3)
    assert "flights/s" in bar.getvalue()
    rows = list(csv.DictReader(out.csv_path.open()))
    (s,) = out.stats
    ok = sum(r["outcome"] == "tracked" for r in rows)
    assert s.flights == 8 and s.outcomes["tracked"] == ok and s.success_rate == ok / 8
    assert s.success_ci95 == wilson_interval(ok, 8)
    errors = sorted(float(r["max_error_m"]) if r["max_error_m"] else math.inf for r in rows)
    assert s.max_error_p50_m == errors[3] and s.max_error_p99_m == errors[7]  # inverted CDF: ceil(p n) - 1
    assert s.worst[0]["max_error_m"] == errors[7] or s.worst[0]["outcome"] != "tracked"
    saved = json.loads(out.summary_path.read_text())
    assert saved["controllers_summary"][0]["flights"] == 8 and saved["hash"] == out.campaign.content_hash()


def test_sensor_quantities_reach_the_flight(tmp_path):
    uncertain = {"pose_noise_m": {"kind": "fixed", "value": 0.002}, "latency_s": 0.01}
    path = write_campaign(tmp_path, flights=2, controllers=("game",), uncertain=uncertain)
    campaign = load_campaign(path)
    _, sitl = flight_sitl(campaign, campaign.mission_configs[0], 1)
    assert sitl.sensors.pose_noise_m == 0.002 and sitl.sensors.latency_s == 0.01 and sitl.sensors.active
    quiet = load_campaign(write_campaign(tmp_path, flights=2, controllers=("game",), uncertain={}, name="quiet"))
    noisy = reproduce_flight(path, tmp_path / "short.yaml", flight=1).row
    clean = reproduce_flight(quiet.source_path, tmp_path / "short.yaml", flight=1).row
    assert noisy["rms_error_m"] != clean["rms_error_m"]
    assert QUANTITY_BY_KEY["latency_s"].unit == "s"


# ---- resume after a real kill ----------------------------------------------------------------------------
def _rows_in(path) -> int:
    try:
        return max(0, path.read_bytes().count(b"\n") - 1)
    except FileNotFoundError:
        return 0


def test_resume_after_a_kill_gives_the_file_of_an_uninterrupted_run(tmp_path):
    path = write_campaign(tmp_path, flights=12, controllers=("game", "game_all"), batch_size=1)
    whole = tmp_path / "whole"
    assert run_gameflight("campaign", path, "-o", whole, "--workers", "1", "--no-figures").returncode == 0
    cut = tmp_path / "cut"
    env = dict(os.environ, COLUMNS="160", NO_COLOR="1")
    cmd = gameflight_cmd() + ["campaign", str(path), "-o", str(cut), "--workers", "2", "--no-figures"]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.monotonic() + 120
    while _rows_in(cut / "flights.csv") < 4 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)  # the campaign and its worker processes, mid-run
    proc.wait(timeout=30)
    kept = _rows_in(cut / "flights.csv")
    assert 4 <= kept < 24, kept
    r = run_gameflight("campaign", path, "-o", cut, "--workers", "2", "--resume", "--no-figures", "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["skipped"] >= kept - 1 and summary["skipped"] + summary["flown"] == 24
    assert (cut / "flights.csv").read_bytes() == (whole / "flights.csv").read_bytes()
    # another campaign's folder is refused, and left as it was
    other = write_campaign(tmp_path, flights=12, seed=8, name="other")
    r = run_gameflight("campaign", other, "-o", cut, "--resume")
    assert r.returncode == 2 and "another campaign" in r.stderr
    assert (cut / "flights.csv").read_bytes() == (whole / "flights.csv").read_bytes()


def test_shipped_campaign_loads_and_its_worlds_are_plausible():
    campaign = load_campaign(ROOT / "campaigns" / "viviani_uncertain.yaml")
    assert campaign.flights == 1000 and len(campaign.controllers) == 7
    mission = campaign.mission_configs[0]
    for i in range(50):
        _, sitl = flight_sitl(campaign, mission, i)
        assert 0.2 < sitl.vehicle_truth.hover_throttle < 0.6
    data = yaml.safe_load((ROOT / "campaigns" / "viviani_uncertain.yaml").read_text())
    assert set(data["uncertain"]) <= set(QUANTITY_BY_KEY)


def test_two_missions_fly_the_same_worlds(tmp_path):
    write_mission(tmp_path, "short")
    write_mission(tmp_path, "shorter", horizon_s=3.5)
    path = write_campaign(tmp_path, flights=2, controllers=("geometric",), missions=("short.yaml", "shorter.yaml"))
    out = run_campaign(path, output=tmp_path / "o", workers=1)
    rows = list(csv.DictReader(out.csv_path.open()))
    assert [(r["mission"], r["flight"]) for r in rows] == [
        ("short", "0"),
        ("short", "1"),
        ("shorter", "0"),
        ("shorter", "1"),
    ]
    assert rows[0]["wind_speed_m_s"] == rows[2]["wind_speed_m_s"] and rows[0]["seed"] == rows[2]["seed"]
    assert rows[0]["final_error_m"] != rows[2]["final_error_m"]  # another mission (3.5 s), another flight
    assert [(s.mission, s.controller) for s in out.stats] == [("short", "geometric"), ("shorter", "geometric")]
    twice = write_campaign(tmp_path, flights=1, missions=("short.yaml", "short.yaml"), name="twice")
    with pytest.raises(Exception, match="named twice"):
        load_campaign(twice)
