"""Shared test helpers: the repository root and a way to run the real `gameflight` command."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def gameflight_cmd() -> list[str]:
    """The installed console script when present (as a user runs it), else the module."""
    script = Path(sys.executable).parent / "gameflight"
    return [str(script)] if script.exists() else [sys.executable, "-m", "gameflight.cli"]


def run_gameflight(*args, cwd=None, timeout=120, env=None) -> subprocess.CompletedProcess:
    full_env = dict(os.environ)
    full_env.update({"COLUMNS": "160", "NO_COLOR": "1"})
    if env:
        full_env.update(env)
    return subprocess.run(
        gameflight_cmd() + [str(a) for a in args],
        cwd=cwd or ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=full_env,
        stdin=subprocess.DEVNULL,
    )


@pytest.fixture
def root() -> Path:
    return ROOT


#: test files that run real processes, real sockets or wall-clock bounds: with pytest-xdist they all run in
#: one worker, one after the other (``--dist loadgroup``), so that they never compete with each other; the
#: other worker takes the simulated-clock and in-process tests, which do not care about load
REALTIME_FILES = {
    "test_ardupilot_e2e.py",
    "test_ardupilot_wire.py",
    "test_cli_edges.py",
    "test_faults_limits.py",
    "test_faults_link.py",
    "test_faults_mission.py",
    "test_faults_relay.py",
    "test_faults_signals.py",
    "test_faults_signing.py",
    "test_faults_wire.py",
    "test_fly_cli.py",
    "test_entry_e2e.py",
    "test_fly_e2e.py",
    "test_fly_link.py",
    "test_fly_watch_process.py",
    "test_pose.py",
    "test_safety_bind.py",
    "test_safety_logs.py",
    "test_safety_replay.py",
    "test_shipped.py",
    "test_mavsdk_watch.py",
    "test_watch_campaign.py",
    "test_signing_spec.py",
    "test_vehicle_sim_link.py",
    "test_vehicle_sim_mavsdk.py",
    "test_vehicle_sim_wire.py",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in REALTIME_FILES:
            item.add_marker(pytest.mark.xdist_group("realtime"))


@pytest.fixture(scope="session", autouse=True)
def _sitl_engine_compiled():
    """Compile the SITL engine's kernel once per environment (numba, cached), before any test runs: the first
    compile takes about a minute and must not land inside a subprocess test's timeout (docs/architecture.md)."""
    from gameflight.sim.kernel import warm_up

    warm_up()
