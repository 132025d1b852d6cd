"""`gameflight fly` against `gameflight sitl --mavlink --autopilot ardupilot`: two real processes, real time.

The logic is covered on a simulated clock (tests/test_ardupilot_lockstep.py); these
are the wall-clock versions (marked ``timing``, out of the default run):
the refusal with GUID_OPTIONS bit 3 clear (exit 2, named, nothing commanded),
then ``--set-params``: set, flown within 2 cm over [6, 14] s, BRAKE, restored;
and Ctrl-C in flight ending in BRAKE (exit 4).
"""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "viviani.yaml"
GAMEFLIGHT = [sys.executable, "-m", "gameflight.cli"]

pytestmark = [pytest.mark.realtime, pytest.mark.slow, pytest.mark.timing]


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _vehicle(port: int, duration: float) -> subprocess.Popen:
    cmd = GAMEFLIGHT + ["sitl", str(MISSION), "--mavlink", f"udpout:127.0.0.1:{port}", "--duration", str(duration)]
    cmd += ["--autopilot", "ardupilot"]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _fly(port: int, log_dir: Path, *extra: str) -> subprocess.Popen:
    cmd = GAMEFLIGHT + ["fly", str(MISSION), "--connection", f"udpin:127.0.0.1:{port}", "--log-dir", str(log_dir)]
    cmd += ["--no-dashboard", "--arm", "--hold-s", "0.5", "--entry", "none", *extra]  # the step start its checks time
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _stop(*procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)


def _max_error_6_14(log_dir: Path) -> float:
    from gameflight.config.mission import load_mission
    from gameflight.sim.log import read_log

    log = read_log(log_dir / "flight.csv")
    t_pose = log["t"] - log["pose_age_s"]
    ref = load_mission(MISSION).build_reference()
    w = (t_pose >= 6.0) & (t_pose <= 14.0)
    assert w.sum() > 0.9 * 8.0 * 200
    return float(np.linalg.norm(log.stack("x", "y", "z")[w] - ref.path.derivatives(t_pose[w])[0], axis=1).max())


def test_refused_with_bit_3_clear_then_flown_with_set_params(tmp_path):
    port = _port()
    veh = _vehicle(port, 60)
    procs = [veh]
    try:
        refused = _fly(port, tmp_path / "refused")
        procs.append(refused)
        out, _ = refused.communicate(timeout=60)
        text = " ".join(out.split())
        assert refused.returncode == 2, out
        assert "GUID_OPTIONS = 0" in text and "Set GUID_OPTIONS = 8" in text and "nothing was commanded" in text
        flown = _fly(port, tmp_path / "flown", "--set-params")
        procs.append(flown)
        out, _ = flown.communicate(timeout=90)
        assert flown.returncode == 0, out
        assert "GUID_OPTIONS set to 8" in out and "GUID_OPTIONS restored to 0" in out
        summary = json.loads((tmp_path / "flown" / "summary.json").read_text())
        assert summary["reason"] == "completed" and summary["handover_mode"] == "BRAKE" and summary["handover_acked"]
        err = _max_error_6_14(tmp_path / "flown")
        print(f"\n[ardupilot] max position error over [6, 14] s: {100 * err:.2f} cm")
        assert err < 0.02
    finally:
        _stop(*procs)
    vout = veh.stdout.read()
    # the refused flight commanded nothing: one arm, one GUIDED, one BRAKE (the flown one)
    arms = [m.start() for m in re.finditer(r" s armed$", vout, re.M)]
    assert len(arms) == 1 and vout.count("-> GUIDED") == 1 and "GUIDED -> BRAKE" in vout, vout
    assert vout.index("param GUID_OPTIONS = 8") < arms[0] < vout.index("param GUID_OPTIONS = 0")


def test_ctrl_c_in_guided_ends_in_brake(tmp_path):
    port = _port()
    veh = _vehicle(port, 60)
    fly = None
    try:
        fly = _fly(port, tmp_path, "--set-params")
        time.sleep(8.0)  # set-up and a few seconds of tracking
        fly.send_signal(signal.SIGINT)
        out, _ = fly.communicate(timeout=30)
        assert fly.returncode == 4, out
        summary = json.loads((tmp_path / "summary.json").read_text())
        assert summary["handover_mode"] == "BRAKE" and summary["handover_acked"], summary
        assert "GUID_OPTIONS restored to 0" in out
    finally:
        _stop(*(p for p in (fly, veh) if p is not None))
    assert "GUIDED -> BRAKE" in veh.stdout.read()
