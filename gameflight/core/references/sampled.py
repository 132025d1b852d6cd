"""A path through sampled positions (a quintic B-spline); the CSV reader is :mod:`gameflight.config.csv_reference`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gameflight.core.references.base import (
    N_LEVELS,
    PositionPath,
    as_points,
    as_times,
    flat_times,
    frozen,
    shaped,
)


@dataclass(frozen=True, eq=False)
class SampledPath(PositionPath):
    """A path through sampled positions, fitted by an interpolating quintic B-spline.

    ``scipy.interpolate.make_interp_spline(t, p, k=5)`` (not-a-knot ends): C^4,
    so velocity, acceleration, jerk and snap are continuous; needs at least 6
    samples with strictly increasing times. ``duration`` is the last time (the
    path is defined on absolute time). Outside [t_first, t_last] it holds the
    end samples with zero derivatives (no polynomial extrapolation).
    World frame z up, m, s.
    """

    times_s: tuple[float, ...]
    positions: tuple[tuple[float, float, float], ...]

    def __post_init__(self):

        t = as_times("sampled path", self.times_s, 6)
        p = as_points("sampled path", self.positions, t.shape[0])
        object.__setattr__(self, "times_s", tuple(float(x) for x in t))
        object.__setattr__(self, "positions", tuple(tuple(float(c) for c in row) for row in p))
        from scipy.interpolate import make_interp_spline  # lazily: scipy.interpolate is ~1 s of a cold start

        spline = make_interp_spline(t, p, k=5, axis=0)
        object.__setattr__(self, "_t", frozen(t))
        object.__setattr__(self, "_splines", tuple([spline] + [spline.derivative(k) for k in range(1, N_LEVELS)]))

    @property
    def duration(self) -> float:
        return self._t[-1]

    @property
    def start_s(self) -> float:
        return self._t[0]

    def derivatives(self, t):
        t, shape = flat_times(t)
        tc = np.clip(t, self._t[0], self._t[-1])
        outside = (t < self._t[0]) | (t > self._t[-1])
        levels = [np.asarray(s(tc)) for s in self._splines]
        for k in range(1, N_LEVELS):
            levels[k][outside] = 0.0
        return shaped(levels, shape)
