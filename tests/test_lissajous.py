"""The Lissajous reference kind: the core path against its closed form, the spec (derived from it) from a mission file.

The kind is one core module, :mod:`gameflight.core.references.lissajous`: its mission spec is made by
:func:`gameflight.config.references.derived_spec` from the class's fields, so nothing in config names it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gameflight.config.mission import load_mission
from gameflight.config.references import PATH_SPECS, DerivedPathSpec, kind_of
from gameflight.core.references.lissajous import Lissajous
from gameflight.errors import InputError, MissionError
from gameflight.planner import plan

VEHICLE = (Path(__file__).resolve().parents[1] / "configs" / "vehicles" / "quad_690g.yaml").as_posix()


def fd(f, t, h=1e-3):
    """Fourth-order central difference, error O(h^4)."""
    return (-f(t + 2 * h) + 8 * f(t + h) - 8 * f(t - h) + f(t - 2 * h)) / (12 * h)


def test_positions_and_every_derivative_match_the_closed_form():
    path = Lissajous(
        center=(1.0, -0.5, 1.5),
        amplitude_x_m=1.2,
        amplitude_y_m=0.8,
        period_s=10.0,
        freq_x=3.0,
        freq_y=2.0,
        phase_deg=math.degrees(0.4),
        amplitude_z_m=0.3,
        freq_z=1.0,
    )
    t = np.linspace(-1.0, 12.0, 53)
    w = 2 * np.pi / 10.0
    levels = path.derivatives(t)
    for n, level in enumerate(levels):
        # d^n/dt^n A sin(k t + d) = A k^n sin(k t + d + n pi/2)
        expect = np.stack(
            [
                1.2 * (3 * w) ** n * np.sin(3 * w * t + 0.4 + n * np.pi / 2),
                0.8 * (2 * w) ** n * np.sin(2 * w * t + n * np.pi / 2),
                0.3 * w**n * np.sin(w * t + n * np.pi / 2),
            ],
            axis=-1,
        )
        if n == 0:
            expect = expect + [1.0, -0.5, 1.5]
        np.testing.assert_allclose(level, expect, atol=1e-12 * max(1.0, (3 * w) ** n))
    for k in range(4):
        numeric = fd(lambda tt, k=k: path.derivatives(tt)[k], t)
        np.testing.assert_allclose(levels[k + 1], numeric, atol=1e-7 * (3 * w) ** (k + 1))
    assert path.duration == 10.0
    # integer ratios: the curve closes after one period
    np.testing.assert_allclose(path.derivatives(np.array([10.0]))[0], path.derivatives(np.array([0.0]))[0], atol=1e-12)
    # level by default, and shapes follow the times
    flat = Lissajous(center=(0, 0, 2.0), amplitude_x_m=1.0, amplitude_y_m=1.0, period_s=8.0)
    pos = flat.derivatives(np.zeros((2, 3)))[0]
    assert pos.shape == (2, 3, 3) and np.all(pos[..., 2] == 2.0)


def test_core_refuses_bad_arguments():
    with pytest.raises(InputError, match=r"lissajous amplitude_x_m must be > 0 \(m\), got 0.0"):
        Lissajous(center=(0, 0, 1), amplitude_x_m=0.0, amplitude_y_m=1.0, period_s=8.0)
    with pytest.raises(InputError, match="lissajous center must be three finite numbers"):
        Lissajous(center=(0, 0), amplitude_x_m=1.0, amplitude_y_m=1.0, period_s=8.0)
    with pytest.raises(InputError, match="lissajous turns must be > 0"):
        Lissajous(center=(0, 0, 1), amplitude_x_m=1.0, amplitude_y_m=1.0, period_s=8.0, turns=0)


def test_the_mission_spec_is_derived_from_the_core_class():
    (spec,) = [c for c in PATH_SPECS if kind_of(c) == "lissajous"]
    assert issubclass(spec, DerivedPathSpec) and spec.core_class is Lissajous
    keys = [
        "center",
        "amplitude_x_m",
        "amplitude_y_m",
        "period_s",
        "freq_x",
        "freq_y",
        "phase_deg",
        "amplitude_z_m",
        "freq_z",
    ]
    assert list(spec.model_fields) == ["kind", *keys]  # turns is CoreOnly: not a mission key
    built = spec(kind="lissajous", center=(0, 0, 1), amplitude_x_m=1.0, amplitude_y_m=0.5, period_s=8.0).build(Path())
    assert built == Lissajous(center=(0, 0, 1), amplitude_x_m=1.0, amplitude_y_m=0.5, period_s=8.0)


def _mission(tmp_path, reference: str) -> Path:
    p = tmp_path / "liss.yaml"
    p.write_text(f"version: 1\nname: liss\nreference:\n{reference}game:\n  alpha: 0.01\nvehicle: {VEHICLE}\n")
    return p


def test_a_mission_flies_a_lissajous(tmp_path):
    m = load_mission(
        _mission(
            tmp_path,
            "  kind: lissajous\n  center: [0, 0, 1.5]\n  amplitude_x_m: 1.0\n"
            "  amplitude_y_m: 0.5\n  period_s: 20\n  phase_deg: 90\n",
        )
    )
    ref = m.build_reference()
    assert ref.duration == 20.0  # natural duration: period_s
    s = ref.sample(np.array([0.0, 5.0]))
    np.testing.assert_allclose(s.pos, [[1.0, 0.0, 1.5], [0.0, 0.0, 1.5]], atol=1e-12)  # x = sin(w t + 90 deg)
    schedule = plan(m)
    assert schedule.horizon == pytest.approx(20.0)


def test_a_bad_lissajous_is_reported_by_field_and_line(tmp_path):
    with pytest.raises(MissionError) as info:
        load_mission(
            _mission(
                tmp_path,
                "  kind: lissajous\n  center: [0, 0, 1.5]\n  amplitude_x_m: -1\n  amplitude_y_m: 0.5\n  period_s: 20\n",
            )
        )
    (problem,) = info.value.problems
    assert problem.path == "reference.amplitude_x_m" and problem.line == 6
    assert problem.message == "Input should be greater than 0 (got -1)"
    with pytest.raises(MissionError) as info:
        load_mission(
            _mission(
                tmp_path,
                "  kind: lissajous\n  center: [0, 0, 1.5]\n  amplitude_x_m: 1\n  amplitude_y_m: 0.5\n  period_s: 20\n"
                "  turns: 2\n",
            )
        )
    (problem,) = info.value.problems
    assert problem.path == "reference.turns" and problem.line == 9
    assert problem.message == "unknown key (not part of the format; check its spelling)"
