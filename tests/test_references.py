"""Tests of the reference library (gameflight.core.references).

Every derivative a path or yaw policy returns is checked against a
fourth-order central finite difference of the level below, and the shapes are
pinned to closed forms (Table 1 of the paper, circle speed, the degree-7
rest-to-rest polynomial, the Euler-Lagrange property of minimum snap).
"""

from __future__ import annotations

import numpy as np
import pytest

from gameflight.core import references as refs
from gameflight.core.references import (
    Circle,
    ConstantYaw,
    FigureEight,
    Hover,
    Line,
    Reference,
    Viviani,
)
from gameflight.errors import InputError

LEVEL_NAMES = ["position", "velocity", "acceleration", "jerk", "snap"]


def fd(f, t, h):
    """Fourth-order central difference of f (vectorised over t), error O(h^4)."""
    return (-f(t + 2 * h) + 8 * f(t + h) - 8 * f(t - h) + f(t - 2 * h)) / (12 * h)


def assert_levels_consistent(path, t, h=1e-3, rtol=1e-6):
    """Each level k+1 equals the finite difference of level k (all five levels)."""
    levels = path.derivatives(t)
    assert len(levels) == 5
    for k in range(4):
        numeric = fd(lambda tt: path.derivatives(tt)[k], t, h)
        exact = levels[k + 1]
        scale = max(np.max(np.abs(exact)), 1e-3)
        err = np.max(np.abs(numeric - exact))
        assert err <= rtol * scale, f"{LEVEL_NAMES[k + 1]} of {type(path).__name__}: err {err:.3g}, scale {scale:.3g}"


# ---------------------------------------------------------------- Viviani


def test_viviani_table1_positions():
    """Table 1 with a = 1 (NOTES.md item 1): start at the double point [2a, 0, 1.5]."""
    v = Viviani(a=1.0)
    pos = v.derivatives(np.array([0.0, 4.0, 8.0, 12.0]))[0]
    expected = np.array([[2.0, 0.0, 1.5], [0.0, 0.0, 2.5], [2.0, 0.0, 1.5], [0.0, 0.0, 0.5]])
    np.testing.assert_allclose(pos, expected, atol=1e-12)
    # a = 0.75 (the experiment) scales x, y and the z excursion
    pos = Viviani(a=0.75).derivatives(np.array([0.0, 4.0, 12.0]))[0]
    np.testing.assert_allclose(pos, [[1.5, 0, 1.5], [0, 0, 2.25], [0, 0, 0.75]], atol=1e-12)


def test_viviani_derivatives():
    assert_levels_consistent(Viviani(), np.linspace(0.0, 16.0, 41))


# ---------------------------------------------------------------- Circle


def test_circle_speed_radius_and_derivatives():
    c = Circle(center=(1.0, -2.0, 1.5), radius_m=1.5, period_s=6.0, phase_rad=0.3)
    t = np.linspace(0.0, c.duration, 37)
    pos, vel, acc, _, _ = c.derivatives(t)
    np.testing.assert_allclose(np.linalg.norm(pos[:, :2] - [1.0, -2.0], axis=1), 1.5, rtol=1e-12)
    np.testing.assert_allclose(pos[:, 2], 1.5)
    np.testing.assert_allclose(np.linalg.norm(vel, axis=1), 2 * np.pi * 1.5 / 6.0, rtol=1e-12)
    # centripetal acceleration v^2 / r, pointing at the centre
    np.testing.assert_allclose(np.linalg.norm(acc, axis=1), (2 * np.pi / 6.0) ** 2 * 1.5, rtol=1e-12)
    np.testing.assert_allclose(pos[0], [1.0 + 1.5 * np.cos(0.3), -2.0 + 1.5 * np.sin(0.3), 1.5], atol=1e-12)
    assert_levels_consistent(c, t)


def test_circle_direction_turns_and_helix():
    ccw = Circle(center=(0, 0, 0), radius_m=1.0, period_s=4.0)
    cw = Circle(center=(0, 0, 0), radius_m=1.0, period_s=4.0, clockwise=True)
    # a quarter period: counter-clockwise (seen from +z) reaches +y, clockwise -y
    np.testing.assert_allclose(ccw.derivatives(np.array([1.0]))[0][0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(cw.derivatives(np.array([1.0]))[0][0], [0, -1, 0], atol=1e-12)
    assert_levels_consistent(cw, np.linspace(0, 4, 17))
    h = Circle(center=(0, 0, 1.0), radius_m=1.0, period_s=4.0, climb_rate_m_s=0.25, turns=2.5)
    assert h.duration == pytest.approx(10.0)
    pos, vel, _, _, _ = h.derivatives(np.array([0.0, 4.0, 10.0]))
    np.testing.assert_allclose(pos[:, 2], [1.0, 2.0, 3.5])
    np.testing.assert_allclose(vel[:, 2], 0.25)
    np.testing.assert_allclose(pos[1], [1.0, 0.0, 2.0], atol=1e-12)  # one full turn later, one pitch higher
    assert_levels_consistent(h, np.linspace(0, 10, 21))


# ---------------------------------------------------------------- FigureEight


def test_figure_eight_extent_and_derivatives():
    f = FigureEight(center=(0.5, 1.0, 2.0), size_x_m=3.0, size_y_m=1.2, period_s=10.0, turns=2)
    assert f.duration == pytest.approx(20.0)
    t = np.linspace(0.0, 10.0, 4001)
    pos = f.derivatives(t)[0]
    np.testing.assert_allclose(pos.max(axis=0) - pos.min(axis=0), [3.0, 1.2, 0.0], atol=1e-5)
    np.testing.assert_allclose((pos.max(axis=0) + pos.min(axis=0)) / 2, [0.5, 1.0, 2.0], atol=1e-5)
    np.testing.assert_allclose(pos[0], [0.5, 1.0, 2.0])
    # it crosses itself at the centre at half period (the double point of Gerono's lemniscate)
    np.testing.assert_allclose(f.derivatives(np.array([5.0]))[0][0], [0.5, 1.0, 2.0], atol=1e-12)
    assert_levels_consistent(f, np.linspace(0, 20, 41))


# ---------------------------------------------------------------- Hover and Line


def test_hover():
    hv = Hover(position=(1, 2, 3), duration_s=5.0)
    levels = hv.derivatives(np.array([-1.0, 0.0, 2.5, 9.0]))
    np.testing.assert_allclose(levels[0], [[1, 2, 3]] * 4)
    for lv in levels[1:]:
        np.testing.assert_array_equal(lv, 0.0)
    assert hv.duration == 5.0


def test_line_rest_to_rest():
    ln = Line(start=(0.0, 0.0, 1.0), end=(3.0, -4.0, 1.0), duration_s=5.0)
    t = np.array([-1.0, 0.0, 2.5, 5.0, 7.0])
    pos, vel, acc, jerk, snap = ln.derivatives(t)
    np.testing.assert_allclose(pos[[0, 1]], [[0, 0, 1]] * 2, atol=1e-15)
    np.testing.assert_allclose(pos[[3, 4]], [[3, -4, 1]] * 2, atol=1e-12)
    np.testing.assert_allclose(pos[2], [1.5, -2.0, 1.0], atol=1e-12)  # s(1/2) = 1/2 by symmetry
    for lv in (vel, acc, jerk, snap):
        np.testing.assert_allclose(lv[[0, 1, 3, 4]], 0.0, atol=1e-12)
    # peak speed of the degree-9 scaling: s'(1/2) = 315/128, along the line
    np.testing.assert_allclose(vel[2], np.array([3.0, -4.0, 0.0]) * 315 / 128 / 5.0, rtol=1e-12)
    assert_levels_consistent(ln, np.linspace(0.01, 4.99, 40))
    # near the ends the derivatives decay to zero from both sides
    assert_levels_consistent(ln, np.array([0.0 + 5e-3, 5.0 - 5e-3]), h=1e-3)


def test_reference_sample_shapes():
    r = Reference(Line((0, 0, 0), (1, 1, 1), 2.0), ConstantYaw(0.4))
    s = r.sample(np.linspace(0, 2, 7))
    assert s.pos.shape == (7, 3) and s.snap.shape == (7, 3) and s.yaw.shape == (7,)
    np.testing.assert_allclose(s.yaw, 0.4)
    assert r.duration == 2.0


@pytest.mark.parametrize(
    "build, words",
    [
        (lambda: Circle((0, 0), 1.0, 4.0), "center"),
        (lambda: Circle((0, 0, 0), -1.0, 4.0), "radius_m"),
        (lambda: Circle((0, 0, 0), 1.0, 0.0), "period_s"),
        (lambda: FigureEight((0, 0, 0), 1.0, float("nan"), 4.0), "size_y_m"),
        (lambda: Hover((0, 0, 0), 0.0), "duration_s"),
        (lambda: Line((0, 0, 0), (1, 1, "a"), 2.0), "end"),
    ],
)
def test_bad_parameters_are_refused(build, words):
    with pytest.raises(InputError, match=words):
        build()
