"""A sinusoidal force per unit mass in the world frame (a periodic push): the mission term ``oscillating_force``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, ClassVar

import numpy as np

from gameflight.core.dynamics import AccelerationFn, OscillationForm, Term, oscillation_acceleration
from gameflight.core.parameters import Finite, Positive, Unit, Vec3

__all__ = ["OscillatingForce"]


@dataclass(frozen=True)
class OscillatingForce(Term):
    """a_D(t) = A sin(2 pi f t + phi), world frame (ENU, z up), m/s^2 (eq. 1b)::

        A = amplitude_m_s2 (per axis, m/s^2),  f = frequency_hz (Hz),  phi = phase_deg pi / 180

    The same phase on every axis: the push swings along the direction of A.
    Mission form: ``sitl.disturbance.oscillating_force: {amplitude_m_s2: [ax, ay, az], frequency_hz: f}``.
    """

    key: ClassVar[str] = "oscillating_force"

    amplitude_m_s2: Annotated[Vec3, Unit("m/s^2")]
    frequency_hz: Annotated[float, Positive, Unit("Hz")]
    phase_deg: Annotated[float, Finite, Unit("deg")] = 0.0

    def acceleration(self, t, v, q):
        shape = np.broadcast_shapes(np.shape(v), np.shape(q)[:-1] + (3,))
        s = np.sin(2.0 * np.pi * self.frequency_hz * np.asarray(t, dtype=float) + math.radians(self.phase_deg))
        return np.broadcast_to(np.asarray(s)[..., None] * np.asarray(self.amplitude_m_s2, dtype=float), shape).copy()

    def acceleration_forms(self) -> tuple[OscillationForm, ...]:
        amp = tuple(float(c) for c in self.amplitude_m_s2)
        return (OscillationForm(amp, 2.0 * math.pi * float(self.frequency_hz), math.radians(self.phase_deg)),)

    def acceleration_fn(self) -> AccelerationFn:
        ax, ay, az = (float(c) for c in self.amplitude_m_s2)
        om, ph = 2.0 * math.pi * float(self.frequency_hz), math.radians(self.phase_deg)

        def a_oscillating(t, vx, vy, vz, qw, qx, qy, qz):
            return oscillation_acceleration(t, ax, ay, az, om, ph)

        return a_oscillating

    def describe(self) -> str:
        a = ", ".join(f"{c:g}" for c in self.amplitude_m_s2)
        return f"oscillating force [{a}] m/s^2 at {self.frequency_hz:g} Hz"
