"""The oscillating-force disturbance term: one core module (gameflight/core/terms/oscillating_force.py) and this test.

Nothing in config names it: its ``sitl.disturbance.oscillating_force`` key is derived from the core class's
fields; here its two forms are checked against the closed form and the one right-hand side, a mission section
naming it is built and refused by field and line, and ``gameflight sitl`` flies under it.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gameflight.config.disturbance import DisturbanceConfig
from gameflight.config.mission import load_mission
from gameflight.core.dynamics import Dynamics
from gameflight.core.quat import quat_normalize, xi_matrix, z_body
from gameflight.core.terms.oscillating_force import OscillatingForce
from gameflight.errors import InputError, MissionError

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
VEHICLE = (Path(__file__).resolve().parents[1] / "configs" / "vehicles" / "quad_690g.yaml").as_posix()


def test_both_forms_are_the_closed_form_and_enter_the_one_rhs():
    term = OscillatingForce(amplitude_m_s2=(0.4, -0.2, 0.1), frequency_hz=0.5, phase_deg=30.0)
    rng = np.random.default_rng(5)
    t = rng.uniform(0, 10, size=7)
    v, q = rng.normal(size=(7, 3)), quat_normalize(rng.normal(size=(7, 4)))
    expect = np.sin(np.pi * t + math.radians(30.0))[:, None] * [0.4, -0.2, 0.1]
    np.testing.assert_allclose(term.acceleration(t, v, q), expect, atol=1e-15)
    fn = term.acceleration_fn()
    for i in range(7):
        np.testing.assert_allclose(fn(t[i], *v[i], *q[i]), expect[i], atol=1e-15)
    dist = DisturbanceConfig(oscillating_force={"amplitude_m_s2": (0.4, -0.2, 0.1), "frequency_hz": 0.5}).build()
    assert dist.terms == (OscillatingForce(amplitude_m_s2=(0.4, -0.2, 0.1), frequency_hz=0.5),)
    assert dist.describe() == "oscillating force [0.4, -0.2, 0.1] m/s^2 at 0.5 Hz"
    dyn = Dynamics(9.81, dist)
    tau, w = 9.5, rng.normal(size=3)
    out = dyn.rhs(t[0], *v[0], *q[0], tau, *w)
    a = tau * z_body(q[0]) - [0, 0, 9.81] + dist.acceleration(t[0], v[0], q[0])
    np.testing.assert_allclose(out, np.concatenate([a, 0.5 * xi_matrix(q[0]) @ w]), atol=1e-12)


def test_core_refuses_bad_arguments():
    with pytest.raises(InputError, match=r"oscillating_force frequency_hz must be > 0 \(Hz\), got 0"):
        OscillatingForce(amplitude_m_s2=(1, 0, 0), frequency_hz=0)
    with pytest.raises(InputError, match="oscillating_force amplitude_m_s2 must be three finite numbers"):
        OscillatingForce(amplitude_m_s2=(1, 0, math.inf), frequency_hz=1)


def _mission(tmp_path, section: str) -> Path:
    text = (
        (MISSIONS / "viviani.yaml")
        .read_text()
        .replace("vehicle: ../configs/vehicles/quad_690g.yaml", f"vehicle: {VEHICLE}")
    )
    text = text.replace("sitl:\n", f"sitl:\n  disturbance:\n{section}", 1)
    p = tmp_path / "push.yaml"
    p.write_text(text)
    return p


GOOD = "    oscillating_force: {amplitude_m_s2: [0.5, 0.0, 0.0], frequency_hz: 0.25}\n"


def test_a_bad_section_is_reported_by_field_and_line(tmp_path):
    path = _mission(tmp_path, "    oscillating_force:\n      amplitude_m_s2: [0.5, 0.0]\n      frequency_hz: -1\n")
    # as for every term of the section today, the line is that of sitl.disturbance (the str-or-section union of
    # SitlConfig.disturbance puts its member's name, DisturbanceConfig, into the path)
    line = path.read_text().splitlines().index("  disturbance:") + 1
    with pytest.raises(MissionError) as info:
        load_mission(path)
    found = {(p.path, p.line, p.message) for p in info.value.problems}
    where = "sitl.disturbance.DisturbanceConfig.oscillating_force"
    assert (f"{where}.frequency_hz", line, "Input should be greater than 0 (got -1)") in found
    assert (f"{where}.amplitude_m_s2[2]", line, "required key is missing") in found


def test_gameflight_sitl_flies_under_it(tmp_path):
    mission = _mission(tmp_path, GOOD)
    assert load_mission(mission).sitl.disturbance_config().build().describe().startswith("oscillating force")
    out = subprocess.run(
        [sys.executable, "-m", "gameflight.cli", "sitl", str(mission), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["disturbance"] == "oscillating force [0.5, 0, 0] m/s^2 at 0.25 Hz"
    # the undisturbed flight's max error is 7.07 mm; a 0.5 m/s^2 push at 0.25 Hz moves the vehicle off the path
    assert 0.01 < summary["max_error_m"] < 0.5
