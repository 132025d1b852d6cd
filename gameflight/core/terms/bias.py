"""Constant biases of the thrust (tau_D) and of the body rates (omega_D), eq. (1b), (1c)."""

from __future__ import annotations

from dataclasses import dataclass

from gameflight.core.dynamics import Term

__all__ = ["ThrustBias", "RateBias"]


@dataclass(frozen=True)
class ThrustBias(Term):
    """A constant thrust bias tau_D (m/s^2 along body z) added to the actual thrust."""

    thrust_m_s2: float = 0.0


@dataclass(frozen=True)
class RateBias(Term):
    """A constant body-rate bias omega_D (rad/s, body FLU) added to the actual rates (paper case 2)."""

    rate_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
