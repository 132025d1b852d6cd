"""A constant world-frame force per mass: the new-term demonstration (core/terms/force.py + ForceConfig)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gameflight.config.disturbance import DisturbanceConfig, ForceConfig
from gameflight.config.mission import load_mission
from gameflight.config.plant import PlantConfig
from gameflight.core.quat import quat_from_yaw
from gameflight.core.state import G_STANDARD, Command, State
from gameflight.errors import MissionError
from gameflight.sim.plant import Plant

VEHICLE = (Path(__file__).resolve().parents[1] / "configs" / "vehicles" / "quad_690g.yaml").as_posix()


def test_hovering_vehicle_accelerates_with_the_force_closed_form():
    a = np.array([0.3, -0.2, 0.1])
    dist = DisturbanceConfig(force=ForceConfig(per_mass_m_s2=tuple(a))).build()
    assert dist.describe() == "force (0.3, -0.2, 0.1) m/s^2"
    start = State(p=np.array([1.0, 2.0, 5.0]), v=np.zeros(3), q=quat_from_yaw(0.7))
    plant = Plant(PlantConfig(ground=False), start, disturbance=dist)
    t = 2.0
    for _ in range(400):
        plant.step(Command(G_STANDARD, np.zeros(3)), 0.005)
    # level thrust cancels gravity: v = a t, p = p0 + a t^2 / 2 (RK4 is exact on a quadratic)
    np.testing.assert_allclose(plant.state.v, a * t, atol=1e-12)
    np.testing.assert_allclose(plant.state.p, start.p + 0.5 * a * t**2, atol=1e-11)
    np.testing.assert_allclose(
        dist.acceleration(0.0, np.zeros((4, 3)), np.tile([1.0, 0, 0, 0], (4, 1))), np.tile(a, (4, 1))
    )


def _mission(tmp_path, section: str) -> Path:
    p = tmp_path / "f.yaml"
    p.write_text(
        "version: 1\nname: f\nreference: {kind: viviani}\ngame: {alpha: 0.01}\n"
        f"vehicle: {VEHICLE}\nsitl:\n  disturbance:\n{section}"
    )
    return p


def test_a_mission_names_the_force_with_the_other_terms(tmp_path):
    m = load_mission(_mission(tmp_path, "    drag: {}\n    force: {per_mass_m_s2: [0.5, 0, 0]}\n"))
    dist = m.sitl.disturbance_config().build()
    assert dist.describe() == "drag D=diag(0.544, 0.386, 0.0) 1/s + force (0.5, 0.0, 0.0) m/s^2"
    assert len(dist.terms) == 2


def test_a_bad_force_is_reported_by_field_and_line(tmp_path):
    with pytest.raises(MissionError) as info:
        load_mission(_mission(tmp_path, "    force: {per_mass_m_s2: [0.5, 0]}\n"))
    # as for every term of the section: the line of `disturbance:` (the union member name is in the path)
    assert any(p.path.endswith("force.per_mass_m_s2[2]") and p.line == 7 for p in info.value.problems)
