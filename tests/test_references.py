"""Tests of the reference library (gameflight.core.references, the CSV reader of gameflight.config).

Every derivative a path or yaw policy returns is checked against a
fourth-order central finite difference of the level below, and the shapes are
pinned to closed forms (Table 1 of the paper, circle speed, the degree-7
rest-to-rest polynomial, the Euler-Lagrange property of minimum snap).
"""

from __future__ import annotations

import numpy as np
import pytest

from gameflight.config.csv_reference import load_csv_reference
from gameflight.core.references import ConstantYaw, Reference
from gameflight.core.references.circle import Circle
from gameflight.core.references.figure_eight import FigureEight
from gameflight.core.references.hover import Hover
from gameflight.core.references.line import _SMOOTHSTEP9, Line
from gameflight.core.references.viviani import Viviani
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
        numeric = fd(lambda tt, k=k: path.derivatives(tt)[k], t, h)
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


# ---------------------------------------------------------------- Waypoints (minimum snap)

from gameflight.core.references.sampled import SampledPath  # noqa: E402
from gameflight.core.references.terminal_hold import TerminalHold, with_terminal_hold  # noqa: E402
from gameflight.core.references.waypoints import Waypoints  # noqa: E402
from gameflight.core.references.yaw import GivenYaw, VelocityYaw  # noqa: E402

WP_TIMES = [2.0, 3.0, 5.0, 5.5, 8.0]
WP_POINTS = [(0.0, 0.0, 1.0), (1.0, 2.0, 1.5), (3.0, 0.5, 2.0), (2.5, -1.0, 1.8), (0.0, 0.0, 1.0)]


def gauss_segments(knots, n=10):
    """Gauss-Legendre nodes and weights on each [knots[i], knots[i+1]] (exact to degree 2n-1)."""
    x, w = np.polynomial.legendre.leggauss(n)
    nodes, weights = [], []
    for a, b in zip(knots[:-1], knots[1:]):
        nodes.append((a + b) / 2 + (b - a) / 2 * x)
        weights.append((b - a) / 2 * w)
    return np.concatenate(nodes), np.concatenate(weights)


def hermite_perturbation(knots, rng):
    """A random C^3 piecewise degree-7 delta(t) that keeps every Waypoints constraint:

    delta = 0 at every waypoint, delta', delta'', delta''' = 0 at both ends, and
    random (but shared, so continuous) first three derivatives at interior waypoints.
    Returns a function giving d^4 delta / dt^4 at times t.
    """
    m = len(knots) - 1
    d = np.zeros((m + 1, 4))  # derivative k (t units) at each waypoint, k = 0..3
    d[1:-1, 1:] = rng.normal(size=(m - 1, 3)) * [1.0, 2.0, 4.0]
    polys = []
    for i in range(m):
        T = knots[i + 1] - knots[i]
        rows, rhs = [], []
        for tau, node in ((0.0, i), (1.0, i + 1)):
            for k in range(4):
                rows.append([np.prod(range(n - k + 1, n + 1)) * tau ** (n - k) if n >= k else 0.0 for n in range(8)])
                rhs.append(d[node, k] * T**k)
        polys.append((np.polynomial.Polynomial(np.linalg.solve(np.array(rows), rhs)), T))

    def snap(t):
        seg = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, m - 1)
        out = np.empty_like(t)
        for i, (poly, T) in enumerate(polys):
            sel = seg == i
            out[sel] = poly.deriv(4)((t[sel] - knots[i]) / T) / T**4
        return out

    return snap


def test_waypoints_two_points_is_the_rest_to_rest_degree7_polynomial():
    wp = Waypoints(times_s=[1.0, 3.0], positions=[(0, 0, 1), (2, -1, 3)])
    t = np.linspace(1.0, 3.0, 9)
    tau = (t - 1.0) / 2.0
    s = 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7
    expected = np.array([0, 0, 1]) + s[:, None] * np.array([2, -1, 2])
    np.testing.assert_allclose(wp.derivatives(t)[0], expected, atol=1e-12)
    assert wp.duration == 3.0 and wp.start_s == 1.0


def test_waypoints_pass_through_and_rest_at_ends():
    wp = Waypoints(times_s=WP_TIMES, positions=WP_POINTS)
    assert wp.duration == 8.0
    pos, vel, acc, jerk, _ = wp.derivatives(np.array(WP_TIMES))
    np.testing.assert_allclose(pos, WP_POINTS, atol=1e-10)
    for lv in (vel, acc, jerk):
        np.testing.assert_allclose(lv[[0, -1]], 0.0, atol=1e-10)
    # it really moves in between (not a trivially zero derivative)
    assert np.max(np.abs(vel[1:-1])) > 0.5
    # outside the waypoint times it holds the end points at rest
    out = wp.derivatives(np.array([0.0, 1.9, 8.1, 20.0]))
    np.testing.assert_allclose(out[0], [WP_POINTS[0]] * 2 + [WP_POINTS[-1]] * 2, atol=1e-10)
    for lv in out[1:]:
        np.testing.assert_array_equal(lv, 0.0)


def test_waypoints_derivatives_match_finite_differences():
    wp = Waypoints(times_s=WP_TIMES, positions=WP_POINTS)
    knots = np.array(WP_TIMES)
    t = np.concatenate([np.linspace(a + 0.01, b - 0.01, 7) for a, b in zip(knots[:-1], knots[1:])])
    assert_levels_consistent(wp, t, h=1e-3)


def test_waypoints_continuity_up_to_snap_and_the_optimal_c6():
    wp = Waypoints(times_s=WP_TIMES, positions=WP_POINTS)
    eps = 1e-9
    for tk in WP_TIMES[1:-1]:
        left, right = wp.derivatives(np.array([tk - eps])), wp.derivatives(np.array([tk + eps]))
        for k in range(5):
            scale = max(1.0, np.max(np.abs(left[k])))
            np.testing.assert_allclose(left[k], right[k], atol=1e-6 * scale, err_msg=f"level {k} at t = {tk}")
    # orders 5 and 6 are not imposed; they come out continuous because the solution is optimal
    knots = np.array(WP_TIMES)
    spans = np.diff(knots)
    for i in range(len(spans) - 1):
        for k in (5, 6):
            for axis in range(3):
                a = np.polynomial.Polynomial(wp.coefficients[i, :, axis]).deriv(k)(1.0) / spans[i] ** k
                b = np.polynomial.Polynomial(wp.coefficients[i + 1, :, axis]).deriv(k)(0.0) / spans[i + 1] ** k
                assert a == pytest.approx(b, rel=1e-6, abs=1e-6 * max(1.0, abs(a))), (i, k, axis)
    # while the 7th derivative does jump: the constraints are not simply C^7 (a single polynomial)
    jumps = [
        abs(wp.coefficients[i, 7, 0] / spans[i] ** 7 - wp.coefficients[i + 1, 7, 0] / spans[i + 1] ** 7)
        for i in range(len(spans) - 1)
    ]
    assert max(jumps) > 1e-3


def test_waypoints_minimum_snap_property():
    """Any admissible perturbation delta is snap-orthogonal to the optimum, so J(p + delta) = J(p) + J(delta)."""
    wp = Waypoints(times_s=WP_TIMES, positions=WP_POINTS)
    knots = np.array(WP_TIMES)
    nodes, weights = gauss_segments(knots)
    snap_p = wp.derivatives(nodes)[4]  # (n, 3)
    cost_p = np.sum(weights[:, None] * snap_p**2, axis=0)
    rng = np.random.default_rng(7)
    for _ in range(20):
        delta = hermite_perturbation(knots, rng)(nodes)
        cost_d = np.sum(weights * delta**2)
        cross = np.sum(weights[:, None] * snap_p * delta[:, None], axis=0)
        assert np.all(np.abs(cross) <= 1e-8 * np.sqrt(cost_p * cost_d)), cross
        for scale in (1e-3, -1e-3, 0.3, -0.3):
            perturbed = np.sum(weights[:, None] * (snap_p + scale * delta[:, None]) ** 2, axis=0)
            assert np.all(perturbed > cost_p)


def test_waypoints_with_uneven_segments():
    """Neighbouring segments 100 times apart in length still solve exactly (the KKT system is equilibrated)."""
    times = [0.0, 0.1, 10.0, 10.1]
    points = [(0, 0, 1), (0.01, 0, 1), (2, 1, 1), (2, 1.01, 1)]
    wp = Waypoints(times_s=times, positions=points)
    np.testing.assert_allclose(wp.derivatives(np.array(times))[0], points, atol=1e-10)
    for tk in times[1:-1]:
        left, right = wp.derivatives(np.array([tk - 1e-11])), wp.derivatives(np.array([tk + 1e-11]))
        for k in range(5):
            np.testing.assert_allclose(left[k], right[k], atol=1e-6 * max(1.0, np.max(np.abs(left[k]))))
    with pytest.raises(InputError, match="ill-conditioned"):
        Waypoints(times_s=[0.0, 0.001, 100.0], positions=[(0, 0, 0), (1, 0, 0), (2, 1, 0)])


@pytest.mark.parametrize(
    "times, points, words",
    [
        ([0.0], [(0, 0, 0)], "at least 2"),
        ([0.0, 2.0, 2.0], [(0, 0, 0)] * 3, r"strictly increasing.*time\[2\] = 2 s"),
        ([0.0, 3.0, 1.0], [(0, 0, 0)] * 3, "strictly increasing"),
        ([0.0, 1.0], [(0, 0, 0)], "2 times but 1 positions"),
        ([0.0, 1.0], [(0, 0), (1, 1)], r"\[x, y, z\]"),
        ([0.0, float("inf")], [(0, 0, 0)] * 2, "finite"),
    ],
)
def test_waypoints_bad_input(times, points, words):
    with pytest.raises(InputError, match=words):
        Waypoints(times_s=times, positions=points)


# ---------------------------------------------------------------- sampled path, CSV


def write_circle_csv(path, yaw_column="yaw", dt=0.1, period=8.0, n_turns=1.0):
    """A circle r = 1.5 m sampled every dt, yaw along the velocity wrapped into (-pi, pi]."""
    t = np.arange(0.0, period * n_turns + dt / 2, dt)
    w = 2 * np.pi / period
    yaw = np.angle(np.exp(1j * (w * t + np.pi / 2)))  # wraps: the loader must unwrap it
    with open(path, "w") as f:
        f.write(f"t,x,y,z,{yaw_column}\n")
        for ti, yi in zip(t, yaw):
            value = np.rad2deg(yi) if yaw_column == "yaw_deg" else yi
            f.write(f"{ti:.6f},{1.5 * np.cos(w * ti):.12f},{1.5 * np.sin(w * ti):.12f},1.0,{value:.12f}\n")
    return Circle(center=(0, 0, 1.0), radius_m=1.5, period_s=period)


@pytest.mark.parametrize("yaw_column", ["yaw", "yaw_deg"])
def test_csv_fit_reproduces_a_sampled_circle(tmp_path, yaw_column):
    truth = write_circle_csv(tmp_path / "c.csv", yaw_column)
    ref = load_csv_reference(tmp_path / "c.csv")
    assert ref.duration == pytest.approx(8.0)
    t = np.linspace(1.0, 7.0, 121) + 0.05  # between samples, away from the not-a-knot ends
    got, exact = ref.path.derivatives(t), truth.derivatives(t)
    # spline error ~ dt^(6-k) |p^(6)| with |p^(6)| = r w^6 = 0.36 m/s^6
    for k, tol in enumerate([1e-6, 1e-5, 1e-4, 2e-3, 3e-2]):
        np.testing.assert_allclose(got[k], exact[k], atol=tol, err_msg=LEVEL_NAMES[k])
    s = ref.sample(t)
    w = 2 * np.pi / 8.0
    np.testing.assert_allclose(np.diff(s.yaw), w * np.diff(t), atol=1e-6)  # unwrapped: no 2 pi jumps
    np.testing.assert_allclose(np.angle(np.exp(1j * (s.yaw - (w * t + np.pi / 2)))), 0.0, atol=1e-6)
    np.testing.assert_allclose(s.yaw_rate, w, atol=1e-5)


def test_sampled_path_and_given_yaw_derivatives():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.3, 0.8, size=12))
    p = rng.normal(size=(12, 3))
    sp = SampledPath(times_s=t, positions=p)
    np.testing.assert_allclose(sp.derivatives(t)[0], p, atol=1e-10)  # interpolates
    inner = np.linspace(t[0] + 0.01, t[-1] - 0.01, 53)
    assert_levels_consistent(sp, inner, h=1e-4, rtol=1e-5)
    gy = GivenYaw(times_s=t, yaw_rad=rng.normal(size=12))
    assert_yaw_rate_consistent(gy, inner)
    before_after = np.array([t[0] - 1.0, t[-1] + 1.0])
    out = sp.derivatives(before_after)
    np.testing.assert_allclose(out[0], p[[0, -1]], atol=1e-10)
    np.testing.assert_array_equal(out[1], 0.0)


def write_rows(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return path


GOOD = ["t,x,y,z,yaw"] + [f"{i * 0.5},{i},0,1,0" for i in range(8)]


@pytest.mark.parametrize(
    "lines, pattern",
    [
        (["t,x,y,yaw"] + GOOD[1:], r"bad\.csv:1: column 'z': missing column"),
        (["t,x,y,z"] + [r[: r.rfind(",")] for r in GOOD[1:]], r"bad\.csv:1: column 'yaw': missing column"),
        (["t,x,y,z,yaw,speed"] + [r + ",1" for r in GOOD[1:]], r"bad\.csv:1: column 'speed': unknown column"),
        (["t,x,y,z,yaw,yaw_deg"] + [r + ",1" for r in GOOD[1:]], r"bad\.csv:1: column 'yaw': .*not both"),
        (GOOD[:4] + ["1.0,3,0,1,0"] + GOOD[5:], r"bad\.csv:5: column 't': time 1 s does not increase .*line 4"),
        (GOOD[:3] + ["0.5,nan,0,1,0"] + GOOD[4:], r"bad\.csv:4: column 'x': value is not finite"),
        (GOOD[:6] + ["2.5,5,0,1,abc"] + GOOD[7:], r"bad\.csv:7: column 'yaw': not a number: 'abc'"),
        (GOOD[:2] + ["0.5,1,0,1"] + GOOD[3:], r"bad\.csv:3: expected 5 fields"),
        (GOOD[:5], r"bad\.csv: needs at least 6 data rows.*got 4"),
        ([], r"bad\.csv: empty file"),
    ],
)
def test_bad_csv_messages(tmp_path, lines, pattern):
    path = write_rows(tmp_path / "bad.csv", lines)
    with pytest.raises(InputError, match=pattern):
        load_csv_reference(path)


def test_csv_missing_file_and_comments(tmp_path):
    with pytest.raises(InputError, match=r"nothere\.csv: reference CSV not found"):
        load_csv_reference(tmp_path / "nothere.csv")
    # comment and blank lines are skipped but line numbers still count them
    lines = ["# recorded path", "t,x,y,z,yaw", ""] + GOOD[1:4] + ["0.2,9,9,9,9"] + GOOD[4:]
    with pytest.raises(InputError, match=r"bad\.csv:7: column 't'"):
        load_csv_reference(write_rows(tmp_path / "bad.csv", lines))
    ok = load_csv_reference(write_rows(tmp_path / "ok.csv", ["# recorded path", ""] + GOOD))
    np.testing.assert_allclose(ok.sample(np.array([1.0])).pos[0], [2.0, 0.0, 1.0], atol=1e-12)


# ---------------------------------------------------------------- yaw policies


def wrap(angle):
    return np.angle(np.exp(1j * np.asarray(angle)))


def assert_yaw_rate_consistent(policy, t, path=None, h=1e-4, rtol=1e-6):
    """The yaw rate equals the finite difference of the yaw (differences wrapped, so branch choice cannot matter)."""
    path = path or Hover((0, 0, 0), 1.0)

    def yaw_at(tt):
        _, vel, acc, _, _ = path.derivatives(tt)
        return policy.yaw(tt, vel, acc)

    yaw0, rate = yaw_at(t)
    fwd = [wrap(yaw_at(t + k * h)[0] - yaw0) for k in (1, 2)]
    bwd = [wrap(yaw_at(t - k * h)[0] - yaw0) for k in (1, 2)]
    numeric = (-fwd[1] + 8 * fwd[0] - 8 * bwd[0] + bwd[1]) / (12 * h)
    scale = max(np.max(np.abs(rate)), 1e-3)
    assert np.max(np.abs(numeric - rate)) <= rtol * scale


def test_given_yaw_unwraps_clamps_and_holds():
    gy = GivenYaw(times_s=[0.0, 1.0, 2.0], yaw_rad=[3.0, -3.0, -2.9])
    yaw, rate = gy.yaw(np.array([0.0, 1.0, 2.0]), None, None)
    np.testing.assert_allclose(yaw, [3.0, 2 * np.pi - 3.0, 2 * np.pi - 2.9], atol=1e-12)  # the short way round
    np.testing.assert_allclose(rate[[0, 2]], 0.0, atol=1e-12)  # clamped ends
    assert rate[1] > 0.0
    yaw, rate = gy.yaw(np.array([-1.0, 5.0]), None, None)
    np.testing.assert_allclose(yaw, [3.0, 2 * np.pi - 2.9])
    np.testing.assert_array_equal(rate, 0.0)
    assert_yaw_rate_consistent(gy, np.linspace(0.05, 1.95, 20))
    with pytest.raises(InputError, match="2 times but 3 yaw"):
        GivenYaw(times_s=[0.0, 1.0], yaw_rad=[0.0, 1.0, 2.0])


def test_velocity_yaw_on_viviani():
    v = Viviani()
    ref = Reference(v, VelocityYaw())
    t = np.linspace(0.0, 16.0, 321)
    s = ref.sample(t)
    np.testing.assert_allclose(wrap(s.yaw - np.arctan2(s.vel[:, 1], s.vel[:, 0])), 0.0, atol=1e-12)
    # the Viviani heading turns at the constant rate w = pi/4: yaw = pi/2 + w t, unwrapped
    np.testing.assert_allclose(s.yaw, np.pi / 2 + np.pi / 4 * t, atol=1e-9)
    np.testing.assert_allclose(s.yaw_rate, np.pi / 4, rtol=1e-12)
    assert_yaw_rate_consistent(VelocityYaw(), t, path=v)
    # an offset adds; unsorted times give the same values as sorted ones
    off = Reference(v, VelocityYaw(offset_rad=0.5)).sample(t[::-1])
    np.testing.assert_allclose(off.yaw[::-1], s.yaw + 0.5, atol=1e-9)


def test_velocity_yaw_rate_on_a_figure_eight():
    f = FigureEight(center=(0, 0, 1), size_x_m=4.0, size_y_m=2.0, period_s=12.0)
    t = np.linspace(0.0, 12.0, 97)
    assert_yaw_rate_consistent(VelocityYaw(), t, path=f, rtol=1e-5)
    assert_yaw_rate_consistent(Reference(f, VelocityYaw()).bound_yaw_policy, t, path=f, rtol=1e-5)
    s = Reference(f, VelocityYaw()).sample(np.linspace(0, 12, 1201))
    assert np.max(np.abs(np.diff(s.yaw))) < 0.1  # continuous along the samples
    assert s.yaw_rate.min() < -0.1 < 0.1 < s.yaw_rate.max()  # it turns both ways


def test_velocity_yaw_holds_below_min_speed():
    ln = Line(start=(0, 0, 1), end=(-3, 3, 1), duration_s=4.0)
    ref = Reference(ln, VelocityYaw(min_speed_m_s=0.2))
    t = np.linspace(-1.0, 5.0, 601)
    s = ref.sample(t)
    speed = np.linalg.norm(s.vel[:, :2], axis=1)
    np.testing.assert_allclose(s.yaw, 3 * np.pi / 4, atol=1e-12)  # along the line, also while (nearly) at rest
    np.testing.assert_array_equal(s.yaw_rate[speed <= 0.2], 0.0)
    assert np.any(speed <= 0.2) and np.any(speed > 0.2)
    still = Reference(Hover((0, 0, 1), 2.0), VelocityYaw(offset_rad=0.7)).sample(t)
    np.testing.assert_array_equal(still.yaw, 0.7)
    np.testing.assert_array_equal(still.yaw_rate, 0.0)


# ---------------------------------------------------------------- terminal hold


def assert_continuous_at(ref, tk, levels=5, eps=1e-10):
    left, right = ref.sample(np.array([tk - eps])), ref.sample(np.array([tk + eps]))
    names = ["pos", "vel", "acc", "jerk", "snap"][:levels] + ["yaw", "yaw_rate"]
    for name in names:
        a, b = getattr(left, name), getattr(right, name)
        assert np.max(np.abs(a - b)) <= 1e-6 * max(1.0, np.max(np.abs(a))), f"{name} jumps at t = {tk}"


@pytest.mark.parametrize("yaw_policy", [ConstantYaw(0.2), VelocityYaw()])
def test_terminal_hold_on_viviani(yaw_policy):
    base = Reference(Viviani(), yaw_policy)
    held = with_terminal_hold(base, hold_s=4.0)
    assert isinstance(held, TerminalHold) and isinstance(held, Reference)
    assert held.reference_end_s == 16.0 and held.brake_s >= 1.0
    assert held.duration == pytest.approx(16.0 + held.brake_s + 4.0)
    end = 16.0 + held.brake_s
    # the original is untouched before its end
    t = np.linspace(0.0, 16.0, 81)
    a, b = held.sample(t), base.sample(t)
    for name in ("pos", "vel", "acc", "jerk", "snap", "yaw", "yaw_rate"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-12)
    # continuous through snap at the junction and at the end of the brake
    assert_continuous_at(held, 16.0)
    assert_continuous_at(held, end)
    # the braking segment is consistent, bounded, and the hover is at rest
    brake = np.linspace(16.0 + 0.01, end - 0.01, 31)
    assert_levels_consistent(held.path, brake, h=1e-3)
    assert_yaw_rate_consistent(held.yaw_policy, brake, path=held.path)
    dense = held.sample(np.linspace(16.0, end, 401))
    assert np.max(np.linalg.norm(dense.acc, axis=1)) <= 2.0 + 1e-9
    hold = held.sample(np.linspace(end, held.duration + 1.0, 50))
    np.testing.assert_allclose(hold.pos, hold.pos[0][None].repeat(50, 0), atol=1e-12)
    for name in ("vel", "acc", "jerk", "snap", "yaw_rate"):
        np.testing.assert_allclose(getattr(hold, name), 0.0, atol=1e-9)
    np.testing.assert_allclose(hold.yaw, hold.yaw[0], atol=1e-12)
    # one dense sampling over the whole horizon: yaw continuous (no 2 pi jump at the junction)
    whole = held.sample(np.linspace(0.0, held.duration, 2001))
    assert np.max(np.abs(np.diff(whole.yaw))) < 0.05


def test_terminal_hold_end_point_minimises_brake_snap():
    """The only free direction of the brake polynomial is the degree-9 smoothstep s(tau) (it moves the end
    point and nothing else at either end); minimality means the snap is orthogonal to s''''."""
    held = with_terminal_hold(Reference(Viviani()), hold_s=1.0)
    nodes, weights = gauss_segments(np.array([16.0, 16.0 + held.brake_s]))
    snap = held.path.derivatives(nodes)[4]
    tau = (nodes - 16.0) / held.brake_s
    s4 = np.polynomial.Polynomial(_SMOOTHSTEP9).deriv(4)(tau) / held.brake_s**4
    cross = np.sum(weights[:, None] * snap * s4[:, None], axis=0)
    norm = np.sqrt(np.sum(weights[:, None] * snap**2, axis=0) * np.sum(weights * s4**2))
    assert np.all(np.abs(cross) <= 1e-9 * norm)


def test_terminal_hold_on_a_rest_to_rest_reference_and_options():
    ln = Reference(Line((0, 0, 1), (2, 0, 1), 3.0), ConstantYaw(0.0))
    held = with_terminal_hold(ln, hold_s=2.0)
    assert held.brake_s == 0.0 and held.duration == pytest.approx(5.0) and held.reference_end_s == 3.0
    s = held.sample(np.array([3.0, 4.0, 5.0, 6.0]))
    np.testing.assert_allclose(s.pos, [[2, 0, 1]] * 4, atol=1e-12)
    np.testing.assert_allclose(s.vel, 0.0, atol=1e-12)
    # an explicit brake length is honoured
    h2 = with_terminal_hold(Reference(Viviani()), hold_s=1.0, brake_s=3.0)
    assert h2.brake_s == 3.0 and h2.duration == pytest.approx(20.0)
    assert_continuous_at(h2, 19.0)
    with pytest.raises(InputError, match="brake_s must be > 0"):
        with_terminal_hold(Reference(Viviani()), hold_s=1.0, brake_s=0.0)
    with pytest.raises(InputError, match="hold_s must be >= 0"):
        with_terminal_hold(ln, hold_s=-1.0)


def test_terminal_hold_brake_time_rule():
    """A fast ending needs a longer brake to keep the peak acceleration under 2 m/s^2."""
    slow = with_terminal_hold(Reference(Circle((0, 0, 1), 1.0, 20.0)), hold_s=1.0)
    fast = with_terminal_hold(Reference(Line((0, 0, 1), (1, 0, 1), 1.0)), hold_s=1.0)
    assert slow.brake_s == 1.0  # 0.31 m/s ends: the 1 s minimum
    assert fast.brake_s == 0.0  # a rest-to-rest line needs none
    quick = with_terminal_hold(Reference(Circle((0, 0, 1), 2.0, 5.0, climb_rate_m_s=1.0)), hold_s=1.0)
    # |v| = 2.7 m/s at the end; braking within 2 m/s^2 takes more than |v| / 2 s
    assert quick.brake_s > np.hypot(2 * np.pi * 2 / 5, 1.0) / 2.0
    dense = quick.sample(np.linspace(5.0, 5.0 + quick.brake_s, 801))
    peak = np.max(np.linalg.norm(dense.acc, axis=1))
    assert peak <= max(2.0, (2 * np.pi / 5) ** 2 * 2.0) + 1e-9


def test_velocity_yaw_holds_first_and_last_heading_of_a_turning_path():
    """Slow stretches hold the heading of the instant the speed crosses min_speed (found here by brentq)."""
    from scipy.optimize import brentq

    wp = Waypoints(times_s=[0.0, 2.0, 4.0], positions=[(0, 0, 1), (2, 0, 1), (2, 2, 1)])
    ref = Reference(wp, VelocityYaw(min_speed_m_s=0.1))

    def excess(tt):
        v = wp.derivatives(np.array([tt]))[1][0]
        return np.hypot(v[0], v[1]) - 0.1

    def heading(tt):
        v = wp.derivatives(np.array([tt]))[1][0]
        return np.arctan2(v[1], v[0])

    t_go, t_stop = brentq(excess, 0.0, 1.0, xtol=1e-14), brentq(excess, 3.0, 4.0, xtol=1e-14)
    t = np.linspace(-0.5, 4.5, 1001)
    s = ref.sample(t)
    fast = np.linalg.norm(s.vel[:, :2], axis=1) > 0.1
    np.testing.assert_allclose(s.yaw[t < t_go], heading(t_go), atol=1e-9)  # before it moves: where it will go
    np.testing.assert_allclose(wrap(s.yaw[t > t_stop] - heading(t_stop)), 0.0, atol=1e-9)  # after: where it went
    np.testing.assert_array_equal(s.yaw_rate[~fast], 0.0)
    assert abs(wrap(heading(t_go) - heading(t_stop))) > 0.5  # the two headings differ
    np.testing.assert_allclose(wrap(s.yaw[fast] - np.arctan2(s.vel[fast, 1], s.vel[fast, 0])), 0.0, atol=1e-12)
    assert np.max(np.abs(np.diff(s.yaw))) < 0.05  # continuous through both switches


@pytest.mark.parametrize(
    "path",
    [
        Waypoints(times_s=[0.0, 3.0, 6.0], positions=[(0, 0, 1), (2, 2, 1), (4, 0, 1)]),
        Viviani(),
        FigureEight(center=(0, 0, 1), size_x_m=4.0, size_y_m=2.0, period_s=12.0, turns=2),
    ],
)
def test_velocity_yaw_in_a_reference_is_a_function_of_time(path):
    """One call over a grid, one call per time, and a shuffled call give the same yaw (no 2 pi or hold drift)."""
    ref = Reference(path, VelocityYaw())
    t = np.linspace(0.0, path.duration, 241)
    together = ref.sample(t).yaw
    one_by_one = np.array([ref.sample(ti).yaw[0] for ti in t])
    np.testing.assert_array_equal(together, one_by_one)
    perm = np.random.default_rng(1).permutation(t.size)
    np.testing.assert_array_equal(ref.sample(t[perm]).yaw, together[perm])


def test_terminal_hold_matches_yaw_acceleration():
    """A figure-eight stopped mid-curve ends with a turning, accelerating heading: the yaw brake must match
    yaw, yaw rate and yaw acceleration (left and right one-sided differences of the rate agree)."""
    f = FigureEight(center=(0, 0, 1), size_x_m=4.0, size_y_m=2.0, period_s=12.0, turns=0.8)
    held = with_terminal_hold(Reference(f, VelocityYaw()), hold_s=1.0)
    end, h = f.duration, 1e-4
    rates = held.sample(end + h * np.array([-2.0, -1.0, 0.0, 1.0, 2.0])).yaw_rate
    left = (3 * rates[2] - 4 * rates[1] + rates[0]) / (2 * h)
    right = (-3 * rates[2] + 4 * rates[3] - rates[4]) / (2 * h)
    assert abs(left) > 0.05  # the test case really has a yaw acceleration to match
    assert right == pytest.approx(left, rel=1e-3)
    assert_continuous_at(held, end)
    assert_continuous_at(held, end + held.brake_s)


def test_velocity_yaw_called_directly_holds_sample_values():
    """Unbound (called with samples only) the holds come from the neighbouring fast samples."""
    wp = Waypoints(times_s=[0.0, 2.0, 4.0], positions=[(0, 0, 1), (2, 0, 1), (2, 2, 1)])
    t = np.linspace(-0.5, 4.5, 501)
    _, vel, acc, _, _ = wp.derivatives(t)
    yaw, rate = VelocityYaw(min_speed_m_s=0.1).yaw(t, vel, acc)
    fast = np.linalg.norm(vel[:, :2], axis=1) > 0.1
    first, last = np.flatnonzero(fast)[[0, -1]]
    np.testing.assert_array_equal(yaw[:first], yaw[first])
    np.testing.assert_array_equal(yaw[last + 1 :], yaw[last])
    np.testing.assert_array_equal(rate[~fast], 0.0)
    assert abs(wrap(yaw[first] - yaw[last])) > 0.5
