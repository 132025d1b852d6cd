"""Issue 10: ``gameflight fly --arm`` from the ground against ``gameflight sitl --mavlink``, real processes.

The simulated PX4 starts on the ground at the origin (``--initial-position 0 0 0``; the helix mission's own
start is in the air at [1, 0, 1]); the flyer plans the entry at the switch (``--entry plan``, fly's default),
flies take-off, join, mission and calm end, and hands over to Hold. Checked from outside the flyer: its exit
code, the vehicle's own LOCAL_POSITION_NED in the flyer's tlog at the end (its true state), the summary file.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_fly_e2e import free_udp_port, stop, tlog_messages

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "helix.yaml"
GAMEFLIGHT = [sys.executable, "-m", "gameflight.cli"]

pytestmark = [pytest.mark.realtime, pytest.mark.slow]


def test_fly_from_the_ground_takes_off_flies_and_ends_at_rest_at_the_end_point(tmp_path):
    from gameflight import frames
    from gameflight.config.mission import load_mission
    from gameflight.planner import plan

    port = free_udp_port()
    vehicle = subprocess.Popen(
        GAMEFLIGHT
        + ["sitl", str(MISSION), "--mavlink", f"udpout:127.0.0.1:{port}", "--duration", "60"]
        + ["--initial-position", "0", "0", "0"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    fly = None
    try:
        cmd = GAMEFLIGHT + ["fly", str(MISSION), "--connection", f"udpin:127.0.0.1:{port}", "--arm"]
        cmd += ["--log-dir", str(tmp_path), "--no-dashboard", "--hold-s", "2"]
        fly = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        out, _ = fly.communicate(timeout=120)
    finally:
        stop(*(p for p in (fly, vehicle) if p is not None))
    assert fly.returncode == 0, out
    assert "entry planned: takeoff" in out, out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["reason"] == "completed" and summary["entry"]["kind"] == "takeoff"
    entry_s = summary["entry"]["entry_s"]
    assert summary["schedule_horizon_s"] == pytest.approx(entry_s + plan(load_mission(MISSION)).horizon, abs=1e-6)
    from gameflight.core.schedule import Schedule

    flown = Schedule.load(tmp_path / "schedule.npz")  # the one schedule flown, written beside the logs
    assert flown.horizon == pytest.approx(summary["schedule_horizon_s"]) and flown.meta["entry"]["kind"] == "takeoff"
    msgs = tlog_messages(tmp_path / "flight.tlog")
    pos = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    p_first = frames.ned_to_enu(np.array([pos[0].x, pos[0].y, pos[0].z]))
    assert np.linalg.norm(p_first) < 0.01  # it started on the ground at the origin
    # the end: the last poses before the hand-over (Hold asked) against the schedule's end point
    hold = next(
        m._timestamp
        for m in msgs
        if m.get_type() == "COMMAND_LONG" and m.command == 176 and (int(m.param2), int(m.param3)) == (4, 3)
    )
    last = [m for m in pos if hold - 0.2 <= m._timestamp <= hold]
    p_end = frames.ned_to_enu(np.array([[m.x, m.y, m.z] for m in last]))
    v_end = frames.ned_to_enu(np.array([[m.vx, m.vy, m.vz] for m in last]))
    target = plan(load_mission(MISSION)).x_nom[-1, 0:3]
    err = float(np.linalg.norm(p_end.mean(axis=0) - target))
    speed = float(np.linalg.norm(v_end, axis=1).max())
    print(f"\nground start, real processes: end {100 * err:.2f} cm from the end point, speed {100 * speed:.2f} cm/s")
    assert err < 0.05 and speed < 0.05


FAR = """version: 1
name: far_hover
reference: {{kind: hover, position: [30.0, 0.0, 1.5], duration_s: 12.0}}
game: {{alpha: 0.01}}
vehicle: {vehicle}
"""


def test_fly_refuses_a_far_start_before_arming_exit_2(tmp_path):
    """Issue 10's far start with real processes: the vehicle on the ground at the origin, a hover at (30, 0, 1.5) m.
    fly exits 2 naming the distance; the vehicle was never armed (its heartbeats, read after fly is gone)."""
    from test_fly_e2e import vehicle_modes_on

    mission = tmp_path / "far.yaml"
    mission.write_text(FAR.format(vehicle=ROOT / "configs" / "vehicles" / "quad_690g.yaml"))
    port = free_udp_port()
    vehicle = subprocess.Popen(
        GAMEFLIGHT + ["sitl", str(mission), "--mavlink", f"udpout:127.0.0.1:{port}", "--duration", "30"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        cmd = GAMEFLIGHT + ["fly", str(mission), "--connection", f"udpin:127.0.0.1:{port}", "--arm"]
        cmd += ["--log-dir", str(tmp_path / "log"), "--no-dashboard"]
        done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
        modes = vehicle_modes_on(port, 2.5)
    finally:
        stop(vehicle)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "30.04 m from the reference's start" in done.stderr and "nothing was armed" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr
    assert modes and not any(armed for _, _, armed in modes), modes
    summary = json.loads((tmp_path / "log" / "summary.json").read_text())
    assert summary["reason"] == "entry refused" and summary["saturation"]["setpoints"] == 0
