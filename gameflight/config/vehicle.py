"""Vehicle files (``configs/vehicles/*.yaml``): mass, thrust model, limits.

The controller works in specific thrust tau (m/s^2). Autopilots take a
normalised collective thrust (0..1) that PX4 passes straight to its mixer,
not rescaled by MPC_THR_HOVER. The thrust model maps one to the other.
``linear``: ``thrust_norm = hover_throttle * tau / g``, so hover (tau = g)
gives ``hover_throttle``.
"""

from __future__ import annotations

import math
from typing import Literal, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from gameflight.core.state import G_STANDARD


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ThrustModel(_Strict):
    """Specific thrust tau (m/s^2) <-> normalised throttle (0..1)."""

    model: Literal["linear"] = "linear"
    #: throttle that holds hover; "auto" reads MPC_THR_HOVER from the autopilot at `fly` time
    hover_throttle: Union[float, Literal["auto"]] = Field(0.5, description="0 < h < 1, or 'auto'")
    #: used for planning and SITL while hover_throttle is "auto" and no autopilot has answered
    assumed_hover_throttle: float = Field(0.5, gt=0.0, lt=1.0)
    min_throttle: float = Field(0.05, ge=0.0, lt=1.0)  #: lowest throttle ever sent (keeps motors spinning)
    max_throttle: float = Field(1.0, gt=0.0, le=1.0)  #: highest throttle ever sent

    @field_validator("hover_throttle")
    @classmethod
    def _hover_range(cls, v):
        if v != "auto" and not (isinstance(v, float) and 0.0 < v < 1.0 and math.isfinite(v)):
            raise ValueError("hover_throttle must be a number strictly between 0 and 1, or 'auto'")
        return v

    @model_validator(mode="after")
    def _limits_order(self):
        if self.min_throttle >= self.max_throttle:
            raise ValueError(f"min_throttle ({self.min_throttle}) must be below max_throttle ({self.max_throttle})")
        h = self.hover()
        if not (self.min_throttle < h < self.max_throttle):
            raise ValueError(f"hover throttle {h} must lie between min_throttle and max_throttle")
        return self

    def hover(self, hover_override: float | None = None) -> float:
        """The hover throttle in use (an autopilot's MPC_THR_HOVER overrides 'auto')."""
        if hover_override is not None:
            return float(hover_override)
        return self.assumed_hover_throttle if self.hover_throttle == "auto" else float(self.hover_throttle)

    def tau_to_throttle(self, tau_m_s2, g: float = G_STANDARD, hover_override: float | None = None):
        """Normalised throttle for a specific thrust (not clipped)."""
        return self.hover(hover_override) * tau_m_s2 / g

    def throttle_to_tau(self, thrust_norm, g: float = G_STANDARD, hover_override: float | None = None):
        """Specific thrust (m/s^2) produced by a normalised throttle."""
        return thrust_norm * g / self.hover(hover_override)

    def tau_limits(self, g: float = G_STANDARD, hover_override: float | None = None) -> tuple[float, float]:
        """(min, max) specific thrust in m/s^2 reachable within the throttle limits."""
        return (
            float(self.throttle_to_tau(self.min_throttle, g, hover_override)),
            float(self.throttle_to_tau(self.max_throttle, g, hover_override)),
        )


#: default rate-loop time constants (s) about body x, y, z: PX4's autotune target, MC_AT_RISE_TIME = 0.14 s
#: closed-loop rise time for roll and pitch and a fixed 0.2 s for yaw (mc_autotune_attitude_control_params.c,
#: mc_autotune_attitude_control.cpp), read as the 10-90 % rise of a first-order lag, T = t_rise / ln 9 = t_rise / 2.2
#: (/work/shared/reference/robust-flight.md section 3.1). A hypothesis, not an identification: fit your own vehicle.
DEFAULT_RATE_TIME_CONSTANT_S = (0.064, 0.064, 0.091)


class RateLoop(_Strict):
    """The autopilot's body-rate loop, as the lag-aware game models it (``game.rate_lag: true``).

    Per body axis a unit-gain first-order lag ``omega_a' = (omega_c - omega_a) / T`` after a pure
    delay ``delay_s``. The game has no delay state: it flies ``T + delay_s`` (the first-order
    approximation ``e^(-s d) ~ 1 / (1 + s d)`` merged into the lag), documented in docs/planning.md.
    """

    time_constant_s: tuple[float, float, float] = DEFAULT_RATE_TIME_CONSTANT_S  #: s, about body x, y, z (FLU)
    delay_s: float = Field(0.0, ge=0.0, le=0.5)  #: pure delay before the lag, s

    @field_validator("time_constant_s")
    @classmethod
    def _positive(cls, v):
        if any((not math.isfinite(x)) or x <= 0 or x > 2.0 for x in v):
            raise ValueError("every rate-loop time constant must be a number in (0, 2] s")
        return v

    def game_lag_s(self) -> tuple[float, float, float]:
        """The lag the game models, T + delay per axis (s)."""
        return tuple(float(t) + float(self.delay_s) for t in self.time_constant_s)


class Vehicle(_Strict):
    """A multicopter: what the planner, the plant and the flyer need to know of it."""

    version: Literal[1] = 1
    name: str = Field(..., min_length=1)
    mass_kg: float = Field(..., gt=0.0, lt=1000.0)  #: kg (reported; the controller works per unit mass)
    thrust: ThrustModel = ThrustModel()
    #: largest body rate ever commanded about body x, y, z (rad/s)
    max_body_rate_rad_s: tuple[float, float, float] = (4.0, 4.0, 2.0)
    #: a reference whose nominal thrust or rates use more than this fraction of the limits is refused
    feasibility_margin: float = Field(0.8, gt=0.0, le=1.0)
    #: the autopilot's rate loop (used only by a mission with ``game.rate_lag: true``)
    rate_loop: RateLoop = RateLoop()

    @field_validator("max_body_rate_rad_s")
    @classmethod
    def _rates_positive(cls, v):
        if any((not math.isfinite(x)) or x <= 0 for x in v):
            raise ValueError("every body-rate limit must be a positive finite number (rad/s)")
        return v
