"""A Lissajous curve, with closed-form derivatives up to snap."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gameflight.core.references.base import PositionPath, flat_times, number, positive, shaped, vec3


@dataclass(frozen=True)
class Lissajous(PositionPath):
    """A Lissajous curve about ``center`` (m, world frame z up)::

        w = 2 pi / period_s
        x*(t) = cx + A sin(a w t + delta)
        y*(t) = cy + B sin(b w t)
        z*(t) = cz + C sin(c w t)        (C = 0: a horizontal curve at height cz)

    with A = ``amplitude_x_m``, B = ``amplitude_y_m``, C = ``amplitude_z_m`` (m),
    the frequency ratios a = ``freq_x``, b = ``freq_y``, c = ``freq_z`` and the
    phase delta = ``phase_rad``. Each derivative is closed form,
    d^n/dt^n sin(k t + d) = k^n sin(k t + d + n pi / 2), up to snap (n = 4).
    With integer ratios the curve closes after one period; ``duration = turns * period_s``,
    and outside [0, duration] the closed form continues.
    """

    center: tuple[float, float, float]  #: m, world z up
    amplitude_x_m: float
    amplitude_y_m: float
    period_s: float  #: s, the period of w (one closed curve for integer ratios)
    freq_x: float = 1.0  #: a, multiples of w
    freq_y: float = 2.0  #: b, multiples of w
    phase_rad: float = np.pi / 2  #: delta, rad
    amplitude_z_m: float = 0.0
    freq_z: float = 1.0  #: c, multiples of w
    turns: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "center", tuple(vec3("lissajous center", self.center)))
        object.__setattr__(self, "amplitude_x_m", positive("lissajous amplitude_x_m", self.amplitude_x_m, "m"))
        object.__setattr__(self, "amplitude_y_m", positive("lissajous amplitude_y_m", self.amplitude_y_m, "m"))
        object.__setattr__(self, "period_s", positive("lissajous period_s", self.period_s, "s"))
        for name in ("freq_x", "freq_y", "freq_z"):
            object.__setattr__(
                self, name, positive(f"lissajous {name}", getattr(self, name), "multiples of 2 pi / period_s")
            )
        object.__setattr__(self, "phase_rad", number("lissajous phase_rad", self.phase_rad, "rad"))
        object.__setattr__(self, "amplitude_z_m", number("lissajous amplitude_z_m", self.amplitude_z_m, "m"))
        object.__setattr__(self, "turns", positive("lissajous turns", self.turns, "turns"))

    @property
    def duration(self) -> float:
        return self.turns * self.period_s

    def derivatives(self, t):
        t, shape = flat_times(t)
        w = 2.0 * np.pi / self.period_s
        axes = (
            (self.amplitude_x_m, self.freq_x * w, self.phase_rad),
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
