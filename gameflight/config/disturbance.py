"""The ``sitl.disturbance`` section of a mission: which disturbance terms act on the plant.

Typed, validated data only; :mod:`gameflight.sim.disturbances` turns it into the
realised terms of eq. (1) (see that module for the equations).
"""

from __future__ import annotations

import math
from typing import Optional

from pydantic import BaseModel, ConfigDict, Field, model_validator

from gameflight.errors import InputError

__all__ = [
    "DisturbanceConfig",
    "DragConfig",
    "RateBiasConfig",
    "WindConfig",
    "GustConfig",
    "PRESETS",
    "preset",
    "FPV_DRAG_D_PER_S",
]

#: Rotor-drag coefficients of uzh-rpg/rpg_quadrotor_control ``parameters/fpv.yaml`` (1/s).
FPV_DRAG_D_PER_S = (0.544, 0.386, 0.0)

# ---------------------------------------------------------------------------
# Mission file section
# ---------------------------------------------------------------------------


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class DragConfig(_Strict):
    """Rotor drag a = -R D R^T v_air (Faessler et al. 2018)."""

    d_per_s: tuple[float, float, float] = Field(FPV_DRAG_D_PER_S, description="diag(D) about body x, y, z, 1/s")

    @model_validator(mode="after")
    def _nonneg(self):
        if any((not math.isfinite(d)) or d < 0 for d in self.d_per_s):
            raise ValueError("drag coefficients must be finite and >= 0 (1/s)")
        return self


class RateBiasConfig(_Strict):
    """Constant body-rate bias omega_D: either explicit, or a fraction of each axis's peak |w*| of the nominal."""

    fraction_of_peak: Optional[float] = Field(None, description="omega_D,i = f * max_t |w*_i(t)| (paper case 2: 0.1)")
    rad_s: Optional[tuple[float, float, float]] = Field(None, description="explicit bias, rad/s, body (FLU)")

    @model_validator(mode="after")
    def _one_of(self):
        if (self.fraction_of_peak is None) == (self.rad_s is None):
            raise ValueError("give exactly one of fraction_of_peak or rad_s")
        return self


class GustConfig(_Strict):
    """Seeded gusts: a sum of sinusoids per world axis with random phases (drawn from the run's Generator)."""

    rms_m_s: float = Field(0.5, ge=0.0, description="RMS gust speed per axis, m/s")
    modes: int = Field(6, ge=1, le=64, description="number of sinusoids per axis")
    min_hz: float = Field(0.05, gt=0.0)
    max_hz: float = Field(1.0, gt=0.0)

    @model_validator(mode="after")
    def _band(self):
        if self.min_hz >= self.max_hz:
            raise ValueError("min_hz must be below max_hz")
        return self


class WindConfig(_Strict):
    """Constant wind (world ENU, m/s), acting through drag, with optional gusts."""

    velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gusts: Optional[GustConfig] = None


class DisturbanceConfig(_Strict):
    """The ``sitl.disturbance`` section of a mission; every term off unless named."""

    drag: Optional[DragConfig] = None
    body_rate_bias: Optional[RateBiasConfig] = None
    thrust_bias_m_s2: float = 0.0
    wind: Optional[WindConfig] = None


#: Named disturbances for ``--disturbance NAME``.
PRESETS: dict[str, DisturbanceConfig] = {
    "none": DisturbanceConfig(),
    "drag": DisturbanceConfig(drag=DragConfig()),
    "rate_bias": DisturbanceConfig(body_rate_bias=RateBiasConfig(fraction_of_peak=0.1)),
    "paper": DisturbanceConfig(drag=DragConfig(), body_rate_bias=RateBiasConfig(fraction_of_peak=0.1)),
    "wind": DisturbanceConfig(
        drag=DragConfig(), wind=WindConfig(velocity_m_s=(1.0, 0.0, 0.0), gusts=GustConfig(rms_m_s=0.5))
    ),
    "thrust_bias": DisturbanceConfig(thrust_bias_m_s2=-0.5),
}


def preset(name: str) -> DisturbanceConfig:
    """The named disturbance preset; raises InputError naming the choices."""
    try:
        return PRESETS[name]
    except KeyError:
        raise InputError(f"unknown disturbance {name!r}; choose one of: {', '.join(PRESETS)}") from None


