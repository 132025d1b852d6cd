"""A straight line, rest to rest, with the degree-9 time scaling."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gameflight.core.references.base import (
    N_LEVELS,
    PositionPath,
    flat_times,
    poly_levels,
    positive,
    shaped,
    vec3,
)

#: ascending coefficients of s(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 + 70 tau^9,
#: the degree-9 time scaling with s(0) = 0, s(1) = 1 and its first four derivatives zero at both ends
_SMOOTHSTEP9 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0])


@dataclass(frozen=True)
class Line(PositionPath):
    """A straight line from ``start`` to ``end`` (m, world z up), rest to rest::

        p*(t) = start + (end - start) s(t / duration_s)
        s(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 + 70 tau^9

    The first four derivatives of s vanish at tau = 0 and tau = 1, so velocity,
    acceleration, jerk and snap are zero at both ends; the peak speed is
    (315/128) |end - start| / duration_s, at mid-time. Before t = 0 it holds
    ``start``, after ``duration_s`` it holds ``end``, with zero derivatives.
    """

    start: tuple[float, float, float]
    end: tuple[float, float, float]
    duration_s: float

    def __post_init__(self):
        object.__setattr__(self, "start", tuple(vec3("line start", self.start)))
        object.__setattr__(self, "end", tuple(vec3("line end", self.end)))
        object.__setattr__(self, "duration_s", positive("line duration_s", self.duration_s, "s"))

    @property
    def duration(self) -> float:
        return self.duration_s

    def derivatives(self, t):
        t, shape = flat_times(t)
        T = self.duration_s
        tau = np.clip(t / T, 0.0, 1.0)
        inside = (t >= 0.0) & (t <= T)
        s_levels = poly_levels(_SMOOTHSTEP9[:, None], tau, T)  # each (N, 1)
        p0, p1 = np.asarray(self.start), np.asarray(self.end)
        d = p1 - p0
        levels = [p0 + s_levels[0] * d]
        for k in range(1, N_LEVELS):
            levels.append(np.where(inside[:, None], s_levels[k] * d, 0.0))
        return shaped(levels, shape)
