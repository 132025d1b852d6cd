"""A horizontal circle, or a helix."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gameflight.core.references.base import (
    PositionPath,
    flat_times,
    number,
    positive,
    shaped,
    vec3,
)


@dataclass(frozen=True)
class Circle(PositionPath):
    """A horizontal circle, or a helix when ``climb_rate_m_s != 0``::

        theta(t) = phase_rad + s w t,   w = 2 pi / period_s,   s = -1 if clockwise else +1
        x*(t) = cx + r cos(theta),  y*(t) = cy + r sin(theta),  z*(t) = cz + climb_rate_m_s t

    World frame z up; counter-clockwise seen from above (+z) unless ``clockwise``.
    It starts at ``center + r [cos(phase), sin(phase), 0]`` and moves at the
    constant horizontal speed ``2 pi r / period_s``. ``duration = turns * period_s``;
    outside [0, duration] the closed form continues (it keeps circling and climbing).
    """

    center: tuple[float, float, float]  #: m, world z up (z at t = 0)
    radius_m: float
    period_s: float  #: time for one turn
    climb_rate_m_s: float = 0.0  #: dz/dt, m/s (a helix when non-zero)
    phase_rad: float = 0.0  #: angle of the start point about world z, from world x
    turns: float = 1.0
    clockwise: bool = False

    def __post_init__(self):
        object.__setattr__(self, "center", tuple(vec3("circle center", self.center)))
        object.__setattr__(self, "radius_m", positive("circle radius_m", self.radius_m, "m"))
        object.__setattr__(self, "period_s", positive("circle period_s", self.period_s, "s"))
        object.__setattr__(self, "climb_rate_m_s", number("circle climb_rate_m_s", self.climb_rate_m_s, "m/s"))
        object.__setattr__(self, "phase_rad", number("circle phase_rad", self.phase_rad, "rad"))
        object.__setattr__(self, "turns", positive("circle turns", self.turns, "turns"))

    @property
    def duration(self) -> float:
        return self.turns * self.period_s

    def derivatives(self, t):
        t, shape = flat_times(t)
        cx, cy, cz = self.center
        r, sgn = self.radius_m, (-1.0 if self.clockwise else 1.0)
        w = 2.0 * np.pi / self.period_s
        th = self.phase_rad + sgn * w * t
        c, s = np.cos(th), np.sin(th)
        zero = np.zeros_like(t)
        pos = np.stack([cx + r * c, cy + r * s, cz + self.climb_rate_m_s * t], axis=-1)
        vel = np.stack([-r * sgn * w * s, r * sgn * w * c, zero + self.climb_rate_m_s], axis=-1)
        acc = np.stack([-r * w**2 * c, -r * w**2 * s, zero], axis=-1)
        jerk = np.stack([r * sgn * w**3 * s, -r * sgn * w**3 * c, zero], axis=-1)
        snap = np.stack([r * w**4 * c, r * w**4 * s, zero], axis=-1)
        return shaped((pos, vel, acc, jerk, snap), shape)
