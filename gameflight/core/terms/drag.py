"""Rotor drag on the air velocity, with the wind (constant + seeded gusts) it acts through."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from gameflight.core.dynamics import AccelerationFn, DragForm, Term, drag_acceleration
from gameflight.core.quat import quat_to_rot

__all__ = ["GustField", "WindField", "RotorDrag"]


@dataclass(frozen=True)
class GustField:
    """A realised gust velocity, a sum of sinusoids per world axis (m/s)::

        w_g,i(t) = sum_k amp[i, k] sin(2 pi freq[k] t + phase[i, k])

    Shapes: ``amp`` (3, K) m/s, ``freq`` (K,) Hz, ``phase`` (3, K) rad.
    """

    amp: np.ndarray
    freq: np.ndarray
    phase: np.ndarray

    def velocity(self, t: np.ndarray | float) -> np.ndarray:
        """Gust velocity at times t, shape (N, 3) for t (N,) or (3,) for a scalar t."""
        t_arr = np.asarray(t, dtype=float)
        arg = 2 * np.pi * self.freq[None, None, :] * np.atleast_1d(t_arr)[:, None, None] + self.phase[None]
        w = np.sum(self.amp[None] * np.sin(arg), axis=-1)
        return w[0] if t_arr.ndim == 0 else w

    def modes(self) -> list[list[tuple[float, float, float]]]:
        """Per world axis, the (amplitude m/s, angular frequency rad/s, phase rad) of each sinusoid, as floats."""
        return [
            [
                (float(self.amp[i, k]), 2 * math.pi * float(self.freq[k]), float(self.phase[i, k]))
                for k in range(len(self.freq))
            ]
            for i in range(3)
        ]


@dataclass(frozen=True)
class WindField:
    """The wind w(t) = constant + gusts (world ENU, m/s); it acts through drag only."""

    velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust: Optional[GustField] = None

    def at(self, t: np.ndarray | float) -> np.ndarray:
        """w(t), world, m/s; (3,) for a scalar t or (N, 3)."""
        t_arr = np.asarray(t, dtype=float)
        base = np.asarray(self.velocity_m_s, dtype=float)
        if t_arr.ndim > 0:
            base = np.broadcast_to(base, t_arr.shape + (3,)).copy()
        if self.gust is not None:
            base = base + self.gust.velocity(t_arr)
        return base


@dataclass(frozen=True)
class RotorDrag(Term):
    """Rotor drag (Faessler, Franchi and Scaramuzza, RA-L 2018), mass-normalised, on the air velocity::

        a_D = -R(q) D R(q)^T (v - w(t)),   D = diag(dx, dy, dz)  (1/s, body axes)

    with the wind w(t) of :class:`WindField` (a wind with D = 0 has no effect).
    """

    d_per_s: tuple[float, float, float]
    wind: WindField = WindField()

    def acceleration(self, t, v, q):
        r = quat_to_rot(q)
        v_air = np.asarray(v, dtype=float) - self.wind.at(t)
        d = np.asarray(self.d_per_s, dtype=float)
        v_body = np.einsum("...ji,...j->...i", r, v_air)  # R^T v_air
        return -np.einsum("...ij,...j->...i", r, d * v_body)

    def acceleration_forms(self) -> tuple[DragForm, ...]:
        """The compiled engine's form: exactly :meth:`acceleration_fn` (none when D = 0)."""
        if not any(c != 0.0 for c in self.d_per_s):
            return ()
        modes = self.wind.gust.modes() if self.wind.gust is not None else [(), (), ()]
        return (
            DragForm(
                d_per_s=tuple(float(c) for c in self.d_per_s),
                wind_m_s=tuple(float(c) for c in self.wind.velocity_m_s),
                gust_modes=tuple(tuple(axis) for axis in modes),
            ),
        )

    def acceleration_fn(self) -> Optional[AccelerationFn]:
        if not any(c != 0.0 for c in self.d_per_s):
            return None  # D = 0: no drag, whatever the wind
        d0, d1, d2 = (float(c) for c in self.d_per_s)
        w0, w1, w2 = (float(c) for c in self.wind.velocity_m_s)
        gust = self.wind.gust.modes() if self.wind.gust is not None else None
        g0, g1, g2 = gust if gust is not None else ((), (), ())
        sin = math.sin

        def a_drag(t, vx, vy, vz, qw, qx, qy, qz):
            ux, uy, uz = vx - w0, vy - w1, vz - w2
            if gust is not None:
                for amp, om, ph in g0:
                    ux -= amp * sin(om * t + ph)
                for amp, om, ph in g1:
                    uy -= amp * sin(om * t + ph)
                for amp, om, ph in g2:
                    uz -= amp * sin(om * t + ph)
            return drag_acceleration(d0, d1, d2, ux, uy, uz, qw, qx, qy, qz)

        return a_drag
