"""Disturbances acting on the SITL plant (the "nature" player of the paper's game).

The plant integrates eq. (1) with the disturbance terms written out::

    p' = v
    v' = -g z_W + (tau + tau_D) z_B(q) + a_D(t, v, q)
    q' = 1/2 [Q^T; W](q) (omega + omega_D)

A :class:`Disturbance` is a resolved, realised set of those terms, all in the
paper's frames (world z up, body z along the thrust):

- rotor drag (Faessler, Franchi and Scaramuzza, RA-L 2018), mass-normalised,
  on the air-relative velocity ``v_air = v - w(t)``::

      a_D = -R(q) D R(q)^T v_air,   D = diag(dx, dy, dz)  (1/s)

  with the wind ``w(t)`` = constant wind + seeded gusts (m/s, world);
- a thrust bias ``tau_D`` (m/s^2) and a body-rate bias ``omega_D`` (rad/s, body).

Disturbances compose with ``+`` (drag coefficients, winds, biases add; gust
modes are superposed). Wind only acts through drag: a wind with ``D = 0`` has
no effect, as in the drag model.

The mission's ``sitl.disturbance`` section (:class:`DisturbanceConfig`) names
the terms; :func:`build_disturbance` resolves the parts that need the
schedule (the rate bias as a fraction of the peak nominal body rate) and
realises the gusts with an injected :class:`numpy.random.Generator`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from gameflight.core.quat import quat_to_rot
from gameflight.config.disturbance import DisturbanceConfig, GustConfig
from gameflight.errors import InputError

__all__ = ["Disturbance", "GustField", "realise_gusts", "build_disturbance"]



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

    def __add__(self, other: "GustField") -> "GustField":
        return GustField(
            amp=np.concatenate([self.amp, other.amp], axis=1),
            freq=np.concatenate([self.freq, other.freq]),
            phase=np.concatenate([self.phase, other.phase], axis=1),
        )


@dataclass(frozen=True)
class Disturbance:
    """The disturbance terms of eq. (1), resolved to numbers (see module docstring)."""

    drag_d_per_s: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: diag(D), 1/s, body axes
    wind_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: constant wind, world (ENU), m/s
    gust: Optional[GustField] = None  #: seeded gusts added to the wind
    thrust_bias_m_s2: float = 0.0  #: tau_D, m/s^2 along body z
    rate_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: omega_D, rad/s, body (FLU)
    #: human-readable names of the parts, for summaries
    parts: tuple[str, ...] = field(default=())

    @classmethod
    def none(cls) -> "Disturbance":
        return cls()

    @property
    def has_drag(self) -> bool:
        return any(d != 0.0 for d in self.drag_d_per_s)

    @property
    def has_wind(self) -> bool:
        return self.gust is not None or any(w != 0.0 for w in self.wind_m_s)

    def __add__(self, other: "Disturbance") -> "Disturbance":
        if self.gust is None:
            gust = other.gust
        elif other.gust is None:
            gust = self.gust
        else:
            gust = self.gust + other.gust
        return Disturbance(
            drag_d_per_s=tuple(a + b for a, b in zip(self.drag_d_per_s, other.drag_d_per_s)),
            wind_m_s=tuple(a + b for a, b in zip(self.wind_m_s, other.wind_m_s)),
            gust=gust,
            thrust_bias_m_s2=self.thrust_bias_m_s2 + other.thrust_bias_m_s2,
            rate_bias_rad_s=tuple(a + b for a, b in zip(self.rate_bias_rad_s, other.rate_bias_rad_s)),
            parts=self.parts + other.parts,
        )

    def wind(self, t: np.ndarray | float) -> np.ndarray:
        """Total wind w(t) (constant + gusts), world frame, m/s; (3,) or (N, 3)."""
        t_arr = np.asarray(t, dtype=float)
        base = np.asarray(self.wind_m_s, dtype=float)
        if t_arr.ndim > 0:
            base = np.broadcast_to(base, t_arr.shape + (3,)).copy()
        if self.gust is not None:
            base = base + self.gust.velocity(t_arr)
        return base

    def acceleration(self, t: np.ndarray | float, v: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Drag acceleration a_D = -R D R^T (v - w(t)), world frame, m/s^2.

        Vectorised reference implementation (the plant uses an unrolled copy).
        Shapes: t scalar or (N,), v (3,) or (N, 3), q (4,) or (N, 4).
        """
        r = quat_to_rot(q)
        v_air = np.asarray(v, dtype=float) - self.wind(t)
        d = np.asarray(self.drag_d_per_s, dtype=float)
        v_body = np.einsum("...ji,...j->...i", r, v_air)  # R^T v_air
        return -np.einsum("...ij,...j->...i", r, d * v_body)

    def describe(self) -> str:
        return " + ".join(self.parts) if self.parts else "none"



def realise_gusts(config: GustConfig, rng: np.random.Generator) -> GustField:
    """Draw a gust field: one frequency in each of K log-spaced bands of [min_hz, max_hz]
    (log-uniform within its band), random phases, equal-energy modes scaled to ``rms_m_s``.

    A sum of K sinusoids of distinct frequencies and amplitude A has RMS A sqrt(K/2)
    (over a long time), so A = rms sqrt(2/K).
    """
    k = config.modes
    edges = np.linspace(np.log(config.min_hz), np.log(config.max_hz), k + 1)
    freq = np.exp(rng.uniform(edges[:-1], edges[1:]))
    phase = rng.uniform(0.0, 2 * np.pi, size=(3, k))
    amp = np.full((3, k), config.rms_m_s * np.sqrt(2.0 / k))
    return GustField(amp=amp, freq=freq, phase=phase)


def build_disturbance(
    config: DisturbanceConfig,
    *,
    u_nom: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
) -> Disturbance:
    """Resolve a :class:`DisturbanceConfig` to a :class:`Disturbance`.

    Parameters
    ----------
    config : the mission's (or a preset's) disturbance section.
    u_nom : (N, 4) nominal inputs [tau, wx, wy, wz] of the schedule; needed when
        the body-rate bias is given as ``fraction_of_peak`` (paper case 2:
        omega_D,i = 0.1 max_t |w*_i(t)|, positive on every axis).
    rng : Generator for the gust phases; required when gusts are configured.
    """
    total = Disturbance()
    if config.drag is not None:
        d = config.drag.d_per_s
        total = total + Disturbance(drag_d_per_s=tuple(float(x) for x in d), parts=(f"drag D=diag{tuple(d)} 1/s",))
    if config.body_rate_bias is not None:
        rb = config.body_rate_bias
        if rb.rad_s is not None:
            bias = tuple(float(x) for x in rb.rad_s)
            label = f"rate bias {bias} rad/s"
        else:
            if u_nom is None:
                raise InputError("a body-rate bias given as fraction_of_peak needs the schedule's nominal rates")
            peak = np.max(np.abs(np.asarray(u_nom)[:, 1:4]), axis=0)
            bias = tuple(float(x) for x in rb.fraction_of_peak * peak)
            label = f"rate bias {rb.fraction_of_peak:g} x peak |w*| = [{', '.join(f'{b:.2e}' for b in bias)}] rad/s"
        total = total + Disturbance(rate_bias_rad_s=bias, parts=(label,))
    if config.thrust_bias_m_s2 != 0.0:
        total = total + Disturbance(
            thrust_bias_m_s2=float(config.thrust_bias_m_s2), parts=(f"thrust bias {config.thrust_bias_m_s2:g} m/s^2",)
        )
    if config.wind is not None:
        gust = None
        label = f"wind {tuple(config.wind.velocity_m_s)} m/s"
        if config.wind.gusts is not None:
            if rng is None:
                raise InputError("gusts need a seeded numpy Generator (pass rng / --seed)")
            gust = realise_gusts(config.wind.gusts, rng)
            label += f" + gusts {config.wind.gusts.rms_m_s:g} m/s rms"
        total = total + Disturbance(
            wind_m_s=tuple(float(x) for x in config.wind.velocity_m_s), gust=gust, parts=(label,)
        )
    return total
