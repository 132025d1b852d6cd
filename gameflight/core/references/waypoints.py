"""A minimum-snap piecewise polynomial through timed waypoints."""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import numpy as np

from gameflight.core.references.base import (
    N_LEVELS,
    PositionPath,
    as_points,
    as_times,
    cost_hessian,
    falling,
    flat_times,
    frozen,
    poly_levels,
    shaped,
    solve_kkt,
)


@dataclass(frozen=True, eq=False)
class Waypoints(PositionPath):
    """A minimum-snap piecewise polynomial through timed waypoints, rest to rest.

    Between waypoints i and i+1 (times t_i < t_{i+1}, T_i = t_{i+1} - t_i) each
    axis is a degree-7 polynomial in tau = (t - t_i) / T_i in [0, 1]; the
    coefficients minimise the integrated squared snap

        J = sum_i int_{t_i}^{t_{i+1}} |d^4 p / dt^4|^2 dt

    subject to p(t_i) = waypoint i, v = a = j = 0 at the first and last waypoint,
    and continuity of velocity, acceleration, jerk and snap at the interior
    waypoints. The equality-constrained QP is solved exactly by its KKT system
    (numpy, one solve for the three axes). The optimum is C^6 at the interior
    waypoints (the Euler-Lagrange conditions of J make the free derivatives
    continuous up to 2 * 4 - 2 = 6), although only C^4 is imposed; with two
    waypoints it is the classic rest-to-rest polynomial
    35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7. Snap is *not* zero at the end
    points (a degree-7 piece cannot also pin it), so it jumps to zero there.

    Times may start at any t0; ``duration`` is the last time (the path is
    defined on absolute time). Before t0 and after the last time it holds the
    end points with zero derivatives. World frame z up, m, s.

    Attributes
    ----------
    coefficients : (M, 8, 3) array
        Ascending coefficients of segment i in its normalised time tau.
    """

    times_s: tuple[float, ...]
    positions: tuple[tuple[float, float, float], ...]

    def __post_init__(self):
        t = as_times("waypoints", self.times_s, 2)
        p = as_points("waypoints", self.positions, t.shape[0])
        object.__setattr__(self, "times_s", tuple(float(x) for x in t))
        object.__setattr__(self, "positions", tuple(tuple(float(c) for c in row) for row in p))
        object.__setattr__(self, "_t", frozen(t))
        object.__setattr__(self, "_spans", frozen(np.diff(t)))
        object.__setattr__(self, "coefficients", frozen(self._solve(t, p)))

    @staticmethod
    def _solve(t: np.ndarray, p: np.ndarray) -> np.ndarray:
        degree, snap_order, rest_order, continuity = 7, 4, 3, 4
        n_c = degree + 1
        spans = np.diff(t)
        n_seg = spans.shape[0]
        # the minimiser does not depend on the unit of time: scale spans to order 1
        spans_n = spans / spans.mean()
        q = cost_hessian(degree, snap_order)
        hessian = np.zeros((n_seg * n_c, n_seg * n_c))
        for i in range(n_seg):
            # int (d^4 p/dt^4)^2 dt = T^-7 int (d^4 c/dtau^4)^2 dtau
            hessian[i * n_c : (i + 1) * n_c, i * n_c : (i + 1) * n_c] = q / spans_n[i] ** 7
        powers = np.arange(n_c)
        rows, rhs = [], []

        def constraint(entries, value):
            row = np.zeros(n_seg * n_c)
            for index, coef in entries:
                row[index] += coef
            rows.append(row)
            rhs.append(value)

        zero3 = np.zeros(3)
        for i in range(n_seg):
            constraint([(i * n_c, 1.0)], p[i])  # p(tau = 0) = waypoint i
            constraint([(i * n_c + n, 1.0) for n in powers], p[i + 1])  # p(tau = 1) = waypoint i+1
        last = (n_seg - 1) * n_c
        for k in range(1, rest_order + 1):
            constraint([(k, 1.0)], zero3)  # d^k p/dt^k = 0 at the start
            f = falling(powers, k)
            constraint([(last + n, f[n]) for n in powers], zero3)  # ... and at the end
        for i in range(n_seg - 1):
            ratio = spans_n[i] / spans_n[i + 1]
            for k in range(1, continuity + 1):
                f = falling(powers, k)
                # c_i^(k)(1) / T_i^k = c_{i+1}^(k)(0) / T_{i+1}^k, multiplied through by T_i^k
                entries = [(i * n_c + n, f[n]) for n in powers]
                entries.append(((i + 1) * n_c + k, -float(factorial(k)) * ratio**k))
                constraint(entries, zero3)
        x = solve_kkt(hessian, np.array(rows), np.array(rhs), "waypoints")
        return x.reshape(n_seg, n_c, 3)

    @property
    def duration(self) -> float:
        return self._t[-1]

    @property
    def start_s(self) -> float:
        """Time of the first waypoint (s)."""
        return self._t[0]

    def derivatives(self, t):
        t, shape = flat_times(t)
        knots = self._t
        seg = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, self._spans.shape[0] - 1)
        span = self._spans[seg]
        tau = np.clip((t - knots[seg]) / span, 0.0, 1.0)
        levels = poly_levels(self.coefficients[seg], tau, span)
        outside = (t < knots[0]) | (t > knots[-1])
        for k in range(1, N_LEVELS):
            levels[k][outside] = 0.0
        return shaped(levels, shape)
