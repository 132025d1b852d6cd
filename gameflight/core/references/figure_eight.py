"""A horizontal figure-eight (the lemniscate of Gerono stretched to a box)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gameflight.core.references.base import (
    PositionPath,
    flat_times,
    positive,
    shaped,
    vec3,
)


@dataclass(frozen=True)
class FigureEight(PositionPath):
    """A horizontal figure-eight, the lemniscate of Gerono stretched to a box::

        x*(t) = cx + (size_x_m / 2) sin(w t)
        y*(t) = cy + (size_y_m / 2) sin(2 w t)        w = 2 pi / period_s
        z*(t) = cz

    (Gerono's curve is x = sin u, y = sin u cos u = sin(2u) / 2.) Its extent is
    exactly size_x_m along world x by size_y_m along world y, centred on
    ``center``; it starts at the centre (the crossing point) heading +x, +y and
    draws one figure-eight per period. ``duration = turns * period_s``; outside
    [0, duration] the closed form continues.
    """

    center: tuple[float, float, float]  #: m, world z up
    size_x_m: float  #: full extent along world x
    size_y_m: float  #: full extent along world y
    period_s: float  #: time for one figure-eight
    turns: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "center", tuple(vec3("figure-eight center", self.center)))
        object.__setattr__(self, "size_x_m", positive("figure-eight size_x_m", self.size_x_m, "m"))
        object.__setattr__(self, "size_y_m", positive("figure-eight size_y_m", self.size_y_m, "m"))
        object.__setattr__(self, "period_s", positive("figure-eight period_s", self.period_s, "s"))
        object.__setattr__(self, "turns", positive("figure-eight turns", self.turns, "turns"))

    @property
    def duration(self) -> float:
        return self.turns * self.period_s

    def derivatives(self, t):
        t, shape = flat_times(t)
        cx, cy, cz = self.center
        ax, ay = self.size_x_m / 2.0, self.size_y_m / 2.0
        w1 = 2.0 * np.pi / self.period_s
        w2 = 2.0 * w1
        s1, c1 = np.sin(w1 * t), np.cos(w1 * t)
        s2, c2 = np.sin(w2 * t), np.cos(w2 * t)
        zero = np.zeros_like(t)
        pos = np.stack([cx + ax * s1, cy + ay * s2, cz + zero], axis=-1)
        vel = np.stack([ax * w1 * c1, ay * w2 * c2, zero], axis=-1)
        acc = np.stack([-ax * w1**2 * s1, -ay * w2**2 * s2, zero], axis=-1)
        jerk = np.stack([-ax * w1**3 * c1, -ay * w2**3 * c2, zero], axis=-1)
        snap = np.stack([ax * w1**4 * s1, ay * w2**4 * s2, zero], axis=-1)
        return shaped((pos, vel, acc, jerk, snap), shape)
