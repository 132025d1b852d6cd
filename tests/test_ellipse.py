"""The ellipse reference kind: one core module (gameflight/core/references/ellipse.py) and this test.

Nothing in config names it: its mission spec is derived from the core class's fields; here it is
checked against its closed form, loaded from a mission, refused by field and line, and flown by
``gameflight sitl``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gameflight.config.mission import load_mission
from gameflight.core.references.ellipse import Ellipse
from gameflight.errors import InputError, MissionError

VEHICLE = (Path(__file__).resolve().parents[1] / "configs" / "vehicles" / "quad_690g.yaml").as_posix()


def fd(f, t, h=1e-3):
    """Fourth-order central difference, error O(h^4)."""
    return (-f(t + 2 * h) + 8 * f(t + h) - 8 * f(t - h) + f(t - 2 * h)) / (12 * h)


def test_positions_and_every_derivative_match_the_closed_form():
    path = Ellipse(center=(0.5, -1.0, 1.2), semi_axis_x_m=1.5, semi_axis_y_m=0.7, period_s=12.0)
    t = np.linspace(-1.0, 14.0, 61)
    w = 2 * np.pi / 12.0
    levels = path.derivatives(t)
    for n, level in enumerate(levels):
        expect = np.stack(
            [1.5 * w**n * np.cos(w * t + n * np.pi / 2), 0.7 * w**n * np.sin(w * t + n * np.pi / 2), 0 * t], axis=-1
        )
        if n == 0:
            expect = expect + [0.5, -1.0, 1.2]
        np.testing.assert_allclose(level, expect, atol=1e-12)
    for k in range(4):
        np.testing.assert_allclose(levels[k + 1], fd(lambda tt, k=k: path.derivatives(tt)[k], t), atol=1e-8)
    assert path.duration == 12.0
    np.testing.assert_allclose(levels[0][0], [0.5 + 1.5 * np.cos(-w), -1.0 + 0.7 * np.sin(-w), 1.2])
    assert path.derivatives(np.zeros((2, 2)))[0].shape == (2, 2, 3)


def test_core_refuses_bad_arguments():
    with pytest.raises(InputError, match=r"ellipse semi_axis_y_m must be > 0 \(m\), got -1"):
        Ellipse(center=(0, 0, 1), semi_axis_x_m=1.0, semi_axis_y_m=-1, period_s=8.0)


def _mission(tmp_path, reference: str) -> Path:
    p = tmp_path / "ellipse.yaml"
    p.write_text(f"version: 1\nname: ellipse\nreference:\n{reference}game:\n  alpha: 0.01\nvehicle: {VEHICLE}\n")
    return p


GOOD = "  kind: ellipse\n  center: [0, 0, 1.5]\n  semi_axis_x_m: 1.0\n  semi_axis_y_m: 0.5\n  period_s: 10\n"


def test_a_mission_names_an_ellipse(tmp_path):
    ref = load_mission(_mission(tmp_path, GOOD)).build_reference()
    assert ref.duration == 10.0  # natural duration: period_s
    np.testing.assert_allclose(ref.sample(np.array([0.0, 2.5])).pos, [[1.0, 0, 1.5], [0, 0.5, 1.5]], atol=1e-12)


def test_a_bad_ellipse_is_reported_by_field_and_line(tmp_path):
    bad = GOOD.replace("semi_axis_y_m: 0.5", "semi_axis_y_m: -0.5") + "  radius_m: 1\n"
    with pytest.raises(MissionError) as info:
        load_mission(_mission(tmp_path, bad))
    found = [(p.path, p.line, p.message) for p in info.value.problems]
    assert found == [
        ("reference.semi_axis_y_m", 7, "Input should be greater than 0 (got -0.5)"),
        ("reference.radius_m", 9, "unknown key (not part of the format; check its spelling)"),
    ]


def test_gameflight_sitl_flies_an_ellipse(tmp_path):
    mission = _mission(tmp_path, GOOD)
    out = subprocess.run(
        [sys.executable, "-m", "gameflight.cli", "sitl", str(mission), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["mission"] == "ellipse" and summary["duration_s"] == pytest.approx(10.0)
    assert summary["max_error_m"] < 0.05
