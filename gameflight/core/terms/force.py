"""A constant force per unit mass in the world frame (a steady push: a tether, a slope wind without drag)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gameflight.core.dynamics import AccelerationFn, ForceForm, Term

__all__ = ["ConstantForce"]


@dataclass(frozen=True)
class ConstantForce(Term):
    """a_D = f / m, constant, world frame (ENU, z up), m/s^2 (eq. 1b)."""

    per_mass_m_s2: tuple[float, float, float]

    def acceleration(self, t, v, q):
        shape = np.broadcast_shapes(np.shape(v), np.shape(q)[:-1] + (3,))
        return np.broadcast_to(np.asarray(self.per_mass_m_s2, dtype=float), shape).copy()

    def acceleration_forms(self) -> tuple[ForceForm, ...]:
        return (ForceForm(tuple(float(c) for c in self.per_mass_m_s2)),)

    def acceleration_fn(self) -> AccelerationFn:
        a = tuple(float(c) for c in self.per_mass_m_s2)

        def a_force(t, vx, vy, vz, qw, qx, qy, qz):
            return a

        return a_force
