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
