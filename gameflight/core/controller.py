"""The game controller: eq. (23) evaluated from a precomputed schedule.

    U(t) = U*(t) - K(t) e(t),   e = X - X*,   K = (1/alpha) B^T P

The measured quaternion is flipped to the hemisphere of q* before the error is
formed (q and -q are the same attitude, NOTES.md). The same object serves the
SITL plant and the MAVLink flight loop.

With an augmented schedule (format version 2, :mod:`gameflight.core.augment`)
the feedback is ``U = U* - K [e, xi, omega_meas - omega*]`` over the present
blocks. The integrator state xi (m s, world frame) lives in the controller:
after each command ``xi += dt e_p`` (forward Euler, dt the controller's period),
each component clamped to +-integral_limit, and not integrated at all while the
command was clipped by the limits (conditional integration, anti-windup) or while
||e_p|| exceeds the schedule's ``integral_engage_m`` (integral separation).
:meth:`GameController.reset` zeroes it (call it on the switch into offboard).
Limits applied downstream (the SITL plant, ``fly``'s setpoint shaper) are reported
with :meth:`GameController.note_clipped`, which undoes the last integration.
A version-1 schedule takes exactly the original path.

With a :class:`~gameflight.core.disturbance_observer.DisturbanceObserver` (``disturbance_observer=``;
beyond the paper, docs/robustness.md) each command first steps the observer with the measured
velocity, then flies the nominal shifted by its estimate
(:func:`~gameflight.core.disturbance_observer.shifted_nominal`: the thrust vector f* - d_hat); the
command is reported to it afterwards, and :meth:`GameController.note_clipped` drops a clipped
interval from it. Without one (the default) nothing of this runs.

Past the horizon (t > t_f) the gains, reference and nominal input are those of the
steady-state hover game at the final point (:mod:`gameflight.core.hold`): the final
position, zero velocity, the final yaw, hover thrust; the vehicle is braked to rest and
held closed loop. A schedule whose meta lacks alpha, beta or gravity keeps its last sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gameflight.core.augment import augmented_error
from gameflight.core.disturbance_observer import DisturbanceObserver, shifted_nominal
from gameflight.core.hold import HoldGains, hold_for_schedule
from gameflight.core.schedule import Schedule
from gameflight.core.state import Command, P, Q, V

__all__ = ["GameController", "CommandLimits"]


@dataclass(frozen=True)
class CommandLimits:
    """Box limits on a command: specific thrust (m/s^2) and body rates (rad/s, per axis)."""

    tau_min: float
    tau_max: float
    omega_max: tuple[float, float, float]

    @classmethod
    def from_vehicle(cls, vehicle, g: float, hover_override: float | None = None) -> CommandLimits:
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
    dt : control period for the integrator, s (default: the schedule's grid step);
        used only with the integral block.
    integral_limit : clamp of each |xi_i|, m s (default: the schedule's
        ``augmentation.integral_limit_m_s``).
    disturbance_observer : an acceleration-disturbance observer whose estimate shifts the nominal
        (module docstring); None (the default): the paper's nominal.
    """

    name = "game"

    def __init__(
        self,
        schedule: Schedule,
        limits: CommandLimits | None = None,
        dt: float | None = None,
        integral_limit: float | None = None,
        disturbance_observer: DisturbanceObserver | None = None,
    ):
        self.schedule = schedule
        self.disturbance_observer = disturbance_observer
        self.limits = limits
        self.saturation_count = 0
        self.last_saturated = False
        self.last_error = np.zeros(10)
        self.augmentation = schedule.augmentation
        self.dt = float(schedule.dt if dt is None else dt)
        if not (self.dt > 0.0 and np.isfinite(self.dt)):
            raise ValueError(f"the controller period dt must be positive, got {dt!r}")
        self.integral_limit = float(self.augmentation.integral_limit if integral_limit is None else integral_limit)
        self.xi = np.zeros(3)  #: integral of the position error, m s (integral block only)
        self.integrator_frozen_count = 0  #: commands after which xi was not integrated (saturated)
        #: integrate xi only while ||e_p|| is below this, m (the schedule's ``integral_engage_m``; None: always)
        self.integral_engage = self.augmentation.integral_engage_m
        self.integrator_separated_count = 0  #: commands after which xi was not integrated (||e_p|| too large)
        self.last_augmented_error = np.zeros(self.augmentation.n_state)
        #: the steady-state hold used for t > horizon (None: the last sample, as before)
        self.hold: HoldGains | None = hold_for_schedule(schedule, limits)
        self._xi_before: np.ndarray | None = None  #: xi before the last command's integration (note_clipped)

    @property
    def needs_body_rates(self) -> bool:
        """Whether :meth:`command` needs the measured body rates (the schedule models the rate-loop lag)."""
        return self.augmentation.rate_lag

    def reset(self) -> None:
        """Clear the counters and the integrator (on the switch into offboard)."""
        self.saturation_count = 0
        self.last_saturated = False
        self.xi = np.zeros(3)
        self.integrator_frozen_count = 0
        self.integrator_separated_count = 0
        self._xi_before = None
        if self.disturbance_observer is not None:
            self.disturbance_observer.reset()

    def nominal(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """K (4, n), X* (10,), U* (4,) at t: the schedule's, or the hold's past the horizon; with a
        disturbance observer, X* and U* shifted by its current estimate (:func:`shifted_nominal`)."""
        k, x_nom, u_nom = self._unshifted_nominal(t)
        obs = self.disturbance_observer
        if obs is not None:
            x_nom, u_nom = shifted_nominal(x_nom, u_nom, obs.d_hat_m_s2, obs.d_dot_hat_m_s3)
        return k, x_nom, u_nom

    def _unshifted_nominal(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.hold is not None and t > self.schedule.horizon:
            return self.hold.K, self.hold.x_ref.copy(), self.hold.u_ref.copy()
        return self.schedule.at(t)

    def error(self, t: float, p: np.ndarray, v: np.ndarray, q: np.ndarray) -> np.ndarray:
        """e = X - X*(t) with the measured q flipped to q*'s hemisphere, shape (10,)."""
        _, x_nom, _ = self.nominal(t)
        return self._error(x_nom, p, v, q)

    @staticmethod
    def _error(x_nom, p, v, q) -> np.ndarray:
        e = np.empty(10)
        e[P] = np.subtract(p, x_nom[P])
        e[V] = np.subtract(v, x_nom[V])
        q = np.asarray(q, dtype=float)
        if q @ x_nom[Q] < 0.0:
            q = -q
        e[Q] = q - x_nom[Q]
        return e

    def command(
        self, t: float, p: np.ndarray, v: np.ndarray, q: np.ndarray, omega: np.ndarray | None = None
    ) -> Command:
        """U(t) of eq. (23): specific thrust (m/s^2) and body rates (rad/s, body frame).

        ``omega`` is the measured body rate (rad/s, body frame, FLU), needed only with the
        rate-lag block (ignored otherwise).
        """
        obs = self.disturbance_observer
        if obs is not None:
            obs.observe(t, v, float(p[2]))
            cmd = (
                self._command_augmented(t, p, v, q, omega) if not self.augmentation.empty else self._command(t, p, v, q)
            )
            obs.sent(t, cmd.tau, q)
            return cmd
        if not self.augmentation.empty:
            return self._command_augmented(t, p, v, q, omega)
        return self._command(t, p, v, q)

    def _command(self, t, p, v, q) -> Command:
        """U = U* - K e (the paper's eq. 23), clipped when the controller has limits."""
        k, x_nom, u_nom = self.nominal(t)
        e = self._error(x_nom, p, v, q)
        self.last_error = e
        u = u_nom - k @ e
        tau, omega = float(u[0]), u[1:4]
        if self.limits is not None:
            tau, omega, sat = self.limits.clip(tau, omega)
            self.last_saturated = sat
            self.saturation_count += int(sat)
        return Command(tau=tau, omega=omega)

    def _command_augmented(self, t, p, v, q, omega_meas) -> Command:
        """U = U* - K e_a, e_a = [e, xi, omega_meas - omega*]; then the anti-windup integration of xi."""
        aug = self.augmentation
        k, x_nom, u_nom = self._unshifted_nominal(t)
        held = self.hold is not None and t > self.schedule.horizon
        omega_nom = (np.zeros(3) if held else self.schedule.omega_at(t)) if aug.rate_lag else None
        obs = self.disturbance_observer
        if obs is not None:
            w_before = u_nom[1:4].copy()
            x_nom, u_nom = shifted_nominal(x_nom, u_nom, obs.d_hat_m_s2, obs.d_dot_hat_m_s3)
            if omega_nom is not None:  # the shift's rates (its d_dot term) are the actual rates' too
                omega_nom = omega_nom + (u_nom[1:4] - w_before)
        e = self._error(x_nom, p, v, q)
        self.last_error = e
        e_a = augmented_error(e, self.xi, omega_meas, omega_nom, aug)
        self.last_augmented_error = e_a
        u = u_nom - k @ e_a
        tau, omega = float(u[0]), u[1:4]
        sat = False
        if self.limits is not None:
            tau, omega, sat = self.limits.clip(tau, omega)
            self.last_saturated = sat
            self.saturation_count += int(sat)
        self._xi_before = None
        if aug.integral:
            if sat:
                self.integrator_frozen_count += 1
            elif self.integral_engage is not None and float(np.linalg.norm(e[P])) > self.integral_engage:
                self.integrator_separated_count += 1  # integral separation: far from the curve, no integration
            else:
                lim = self.integral_limit
                self._xi_before = self.xi
                self.xi = np.clip(self.xi + self.dt * e[P], -lim, lim)
        return Command(tau=tau, omega=omega)

    def note_clipped(self, clipped: bool) -> None:
        """Tell the controller that its last command was clipped downstream (a plant, a setpoint shaper).

        Anti-windup for limits the controller does not apply itself: with ``clipped`` the
        integration of xi done by the last :meth:`command` is undone (conditional integration,
        as if that command had been clipped here) and counted in :attr:`integrator_frozen_count`.
        Call it at most once per command; without the integral block it does nothing. A disturbance
        observer does not integrate a clipped interval.
        """
        if clipped and self.disturbance_observer is not None:
            self.disturbance_observer.skip()
        if clipped and self._xi_before is not None:
            self.xi = self._xi_before
            self.integrator_frozen_count += 1
        self._xi_before = None
