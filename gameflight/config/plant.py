"""The ``sitl.plant`` section of a mission: options of the SITL plant (:mod:`gameflight.sim.plant`)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["PlantConfig"]


class PlantConfig(BaseModel):
    """Options of the plant (the ``sitl.plant`` section of a mission)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    physics_rate_hz: float = Field(1000.0, gt=0.0, le=1e6, description="RK4 substep rate, Hz")
    rate_time_constant_s: float = Field(0.0, ge=0.0, description="first-order lag of body rates, s (0 = off)")
    thrust_time_constant_s: float = Field(0.0, ge=0.0, description="first-order lag of thrust, s (0 = off)")
    ground: bool = Field(True, description="the vehicle cannot sink below z = 0")
    saturate: bool = Field(True, description="clip tau and body rates to the vehicle's limits (when a vehicle is given)")
