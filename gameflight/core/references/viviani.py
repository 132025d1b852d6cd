"""The Viviani curve of the paper's Table 1."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gameflight.core.references.base import (
    PositionPath,
)


@dataclass(frozen=True)
class Viviani(PositionPath):
    """The Viviani curve of the paper's Table 1 (NOTES.md item 1)::

        x*(t) = a (1 + cos(w t)),  y*(t) = a sin(w t),  z*(t) = a sin(w t / 2) + z0

    with w = pi/4 rad/s (x, y repeat every 8 s; the whole curve takes 16 s).
    It starts at [2a, 0, z0], the double point of the curve.
    """

    a: float = 1.0  #: m (1.0 in the paper's simulations, 0.75 in its experiment)
    z0: float = 1.5  #: m, height of the double point
    omega: float = np.pi / 4  #: rad/s
    duration: float = 16.0  #: s, one full curve at the default omega

    def derivatives(self, t):
        t = np.asarray(t, dtype=float)
        a, w = self.a, self.omega
        h = w / 2
        c, s = np.cos(w * t), np.sin(w * t)
        ch, sh = np.cos(h * t), np.sin(h * t)
        pos = np.stack([a * (1 + c), a * s, a * sh + self.z0], axis=-1)
        vel = np.stack([-a * w * s, a * w * c, a * h * ch], axis=-1)
        acc = np.stack([-a * w**2 * c, -a * w**2 * s, -a * h**2 * sh], axis=-1)
        jerk = np.stack([a * w**3 * s, -a * w**3 * c, -a * h**3 * ch], axis=-1)
        snap = np.stack([a * w**4 * c, a * w**4 * s, a * h**4 * sh], axis=-1)
        return pos, vel, acc, jerk, snap
