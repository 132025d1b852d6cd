"""The game controller: eq. (23) evaluated from a precomputed schedule.

    U(t) = U*(t) - K(t) e(t),   e = X - X*,   K = (1/alpha) B^T P

The measured quaternion is flipped to the hemisphere of q* before the error is
formed (q and -q are the same attitude, NOTES.md). The same object serves the
SITL plant and the MAVLink flight loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gameflight.core.schedule import Schedule
from gameflight.core.state import Command

__all__ = ["GameController", "CommandLimits"]


@dataclass(frozen=True)
class CommandLimits:
    """Box limits on a command: specific thrust (m/s^2) and body rates (rad/s, per axis)."""

    tau_min: float
    tau_max: float
    omega_max: tuple[float, float, float]

    @classmethod
    def from_vehicle(cls, vehicle, g: float, hover_override: float | None = None) -> "CommandLimits":
        lo, hi = vehicle.thrust.tau_limits(g, hover_override)
        return cls(tau_min=lo, tau_max=hi, omega_max=tuple(float(x) for x in vehicle.max_body_rate_rad_s))

    def clip(self, tau: float, omega: np.ndarray) -> tuple[float, np.ndarray, bool]:
        """Clip to the box; returns (tau, omega, saturated)."""
        lim = np.asarray(self.omega_max)
        tau_c = min(max(tau, self.tau_min), self.tau_max)
        omega_c = np.clip(omega, -lim, lim)
        saturated = tau_c != tau or bool(np.any(omega_c != omega))
        return tau_c, omega_c, saturated


class GameController:
    """Eq. (23) from a schedule.

    Parameters
    ----------
    schedule : the gain schedule (``gameflight plan`` output)
    limits : optional :class:`CommandLimits`; when given, commands are clipped and
        saturation is counted in :attr:`saturation_count`.
    """

    name = "game"

    def __init__(self, schedule: Schedule, limits: CommandLimits | None = None):
        self.schedule = schedule
        self.limits = limits
        self.saturation_count = 0
        self.last_saturated = False
        self.last_error = np.zeros(10)

    def reset(self) -> None:
        self.saturation_count = 0
        self.last_saturated = False

    def error(self, t: float, p: np.ndarray, v: np.ndarray, q: np.ndarray) -> np.ndarray:
        """e = X - X*(t) with the measured q flipped to q*'s hemisphere, shape (10,)."""
        _, x_nom, _ = self.schedule.at(t)
        return self._error(x_nom, p, v, q)

    @staticmethod
    def _error(x_nom, p, v, q) -> np.ndarray:
        e = np.empty(10)
        e[0:3] = np.subtract(p, x_nom[0:3])
        e[3:6] = np.subtract(v, x_nom[3:6])
        q = np.asarray(q, dtype=float)
        if q @ x_nom[6:10] < 0.0:
            q = -q
        e[6:10] = q - x_nom[6:10]
        return e

    def command(self, t: float, p: np.ndarray, v: np.ndarray, q: np.ndarray) -> Command:
        """U(t) of eq. (23): specific thrust (m/s^2) and body rates (rad/s, body frame)."""
        k, x_nom, u_nom = self.schedule.at(t)
        e = self._error(x_nom, p, v, q)
        self.last_error = e
        u = u_nom - k @ e
        tau, omega = float(u[0]), u[1:4]
        if self.limits is not None:
            tau, omega, sat = self.limits.clip(tau, omega)
            self.last_saturated = sat
            self.saturation_count += int(sat)
        return Command(tau=tau, omega=omega)
