"""A horizontal ellipse, with closed-form derivatives up to snap: the mission kind ``ellipse``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, ClassVar

import numpy as np

from gameflight.core.parameters import Positive, Unit, Vec3
from gameflight.core.references.base import PositionPath, flat_times, shaped


@dataclass(frozen=True)
class Ellipse(PositionPath):
    """A horizontal ellipse about ``center`` (m, world frame z up), counter-clockwise seen from above::

        w = 2 pi / period_s
        x*(t) = cx + a cos(w t),   y*(t) = cy + b sin(w t),   z*(t) = cz

    with the semi-axes a = ``semi_axis_x_m`` (along world x) and b = ``semi_axis_y_m``
    (along world y), m. It starts at ``center + [a, 0, 0]``; d^n/dt^n cos(w t) =
    w^n cos(w t + n pi / 2) (and likewise sin), up to snap (n = 4).
    ``duration = period_s`` (one lap); outside [0, duration] the closed form continues.
    """

    kind: ClassVar[str] = "ellipse"
    duration_field: ClassVar[str] = "period_s"

    center: Annotated[Vec3, Unit("m")]
    semi_axis_x_m: Annotated[float, Positive, Unit("m")]  #: a
    semi_axis_y_m: Annotated[float, Positive, Unit("m")]  #: b
    period_s: Annotated[float, Positive, Unit("s")]  #: time for one lap

    @property
    def duration(self) -> float:
        return self.period_s

    def derivatives(self, t):
        t, shape = flat_times(t)
        w = 2.0 * np.pi / self.period_s
        levels = [np.zeros((t.shape[0], 3)) for _ in range(5)]
        for n in range(5):
            levels[n][:, 0] = self.semi_axis_x_m * w**n * np.cos(w * t + n * np.pi / 2)
            levels[n][:, 1] = self.semi_axis_y_m * w**n * np.sin(w * t + n * np.pi / 2)
        levels[0] += np.asarray(self.center)
        return shaped(levels, shape)
