"""Hold still at a point."""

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
class Hover(PositionPath):
    """Hold still at ``position`` (m, world z up) for ``duration_s``; every derivative is zero."""

    position: tuple[float, float, float]
    duration_s: float

    def __post_init__(self):
        object.__setattr__(self, "position", tuple(vec3("hover position", self.position)))
        object.__setattr__(self, "duration_s", positive("hover duration_s", self.duration_s, "s"))

    @property
    def duration(self) -> float:
        return self.duration_s

    def derivatives(self, t):
        t, shape = flat_times(t)
        pos = np.broadcast_to(np.asarray(self.position), (t.shape[0], 3)).copy()
        zero = np.zeros((t.shape[0], 3))
        return shaped((pos, zero, zero, zero, zero), shape)
