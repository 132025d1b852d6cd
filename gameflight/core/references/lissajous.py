"""A Lissajous curve, with closed-form derivatives up to snap: the mission kind ``lissajous``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, ClassVar

import numpy as np

from gameflight.core.parameters import CoreOnly, Finite, Positive, Unit, Vec3
from gameflight.core.references.base import PositionPath, flat_times, shaped

#: the unit of the frequency ratios
_RATIO = Unit("multiples of 2 pi / period_s")


@dataclass(frozen=True)
class Lissajous(PositionPath):
    """A Lissajous curve about ``center`` (m, world frame z up)::

        w = 2 pi / period_s,   delta = phase_deg pi / 180
        x*(t) = cx + A sin(a w t + delta)
        y*(t) = cy + B sin(b w t)
        z*(t) = cz + C sin(c w t)        (C = 0: a horizontal curve at height cz)

    with A = ``amplitude_x_m``, B = ``amplitude_y_m``, C = ``amplitude_z_m`` (m),
    the frequency ratios a = ``freq_x``, b = ``freq_y``, c = ``freq_z`` and the
    phase ``phase_deg``. Each derivative is closed form,
    d^n/dt^n sin(k t + d) = k^n sin(k t + d + n pi / 2), up to snap (n = 4).
    With integer ratios the curve closes after one period; ``duration = turns * period_s``
    (a mission flies one period, or its ``horizon_s``), and outside [0, duration] the closed form continues.
    """

    kind: ClassVar[str] = "lissajous"
    duration_field: ClassVar[str] = "period_s"

    center: Annotated[Vec3, Unit("m")]
    amplitude_x_m: Annotated[float, Positive, Unit("m")]  #: A
    amplitude_y_m: Annotated[float, Positive, Unit("m")]  #: B
    period_s: Annotated[float, Positive, Unit("s")]  #: the period of w (one closed curve for integer ratios)
    freq_x: Annotated[float, Positive, _RATIO] = 1.0  #: a
    freq_y: Annotated[float, Positive, _RATIO] = 2.0  #: b
    phase_deg: Annotated[float, Finite, Unit("deg")] = 90.0  #: delta
    amplitude_z_m: Annotated[float, Finite, Unit("m")] = 0.0  #: C (0: level at center z)
    freq_z: Annotated[float, Positive, _RATIO] = 1.0  #: c
    turns: Annotated[float, Positive, CoreOnly, Unit("turns")] = 1.0

    @property
    def duration(self) -> float:
        return self.turns * self.period_s

    def derivatives(self, t):
        t, shape = flat_times(t)
        w = 2.0 * np.pi / self.period_s
        axes = (
            (self.amplitude_x_m, self.freq_x * w, math.radians(self.phase_deg)),
            (self.amplitude_y_m, self.freq_y * w, 0.0),
            (self.amplitude_z_m, self.freq_z * w, 0.0),
        )
        levels = [np.empty((t.shape[0], 3)) for _ in range(5)]
        for i, (amp, k, delta) in enumerate(axes):
            s, c = np.sin(k * t + delta), np.cos(k * t + delta)
            levels[0][:, i] = amp * s
            levels[1][:, i] = amp * k * c
            levels[2][:, i] = -amp * k**2 * s
            levels[3][:, i] = -amp * k**3 * c
            levels[4][:, i] = amp * k**4 * s
        levels[0] += np.asarray(self.center)
        return shaped(levels, shape)
