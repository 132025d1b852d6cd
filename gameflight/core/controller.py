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

import math
from dataclasses import dataclass

import numpy as np

from gameflight.core.disturbance_observer import DisturbanceObserver, shift_nominal
from gameflight.core.hold import HoldGains, hold_for_schedule
from gameflight.core.schedule import Schedule
from gameflight.core.state import Command

__all__ = ["GameController", "CommandLimits", "game_nominal", "game_command", "integrate_xi"]


# ------------------------------------------------------------------------------------------------------------
# The law as plain functions on floats and arrays (outputs preallocated): GameController calls them, and the
# compiled engine (gameflight.sim.kernel, through gameflight.sim.compiled) calls the same functions compiled.


def game_nominal(t, t0, dt, horizon, has_hold, k_s, x_s, u_s, w_s, hold_k, hold_x, hold_u, kt, xn, un, wn):
    """K (4, n), X* (10), U* (4), omega* (3) at t into kt, xn, un, wn: the schedule's samples (k_s (N, 4, n),
    x_s (N, 10), u_s (N, 4), w_s (N, 3); grid t0 + i dt) linearly interpolated, q* renormalised; past the
    horizon with a hold (``has_hold``) the hold's K, X_h, U_h and omega* = 0. Returns whether the hold is in
    force."""
    if has_hold and t > horizon:
        kt[:, :] = hold_k
        xn[:] = hold_x
        un[:] = hold_u
        wn[:] = 0.0
        return True
    xx = (t - t0) / dt
    n1 = k_s.shape[0] - 1
    if not xx > 0.0:  # also NaN: the first sample
        i, w = 0, 0.0
    elif xx >= n1:
        i, w = n1 - 1, 1.0
    else:
        i = int(xx)
        w = xx - i
    kt[:, :] = k_s[i] + w * (k_s[i + 1] - k_s[i])
    xn[:] = x_s[i] + w * (x_s[i + 1] - x_s[i])
    qn = math.sqrt(xn[6] * xn[6] + xn[7] * xn[7] + xn[8] * xn[8] + xn[9] * xn[9])
    for j in range(6, 10):
        xn[j] = xn[j] / qn
    un[:] = u_s[i] + w * (u_s[i + 1] - u_s[i])
    wn[:] = w_s[i] + w * (w_s[i + 1] - w_s[i])
    return False


def game_command(kt, xe, ue, we, meas, xi, omega_meas, integral, rate_lag, ea, u):
    """Eq. (23) with its blocks: e_a = [X - X* (q flipped to q*'s hemisphere), xi, omega_meas - omega*] over
    the present blocks into ea (n,), U = U* - K e_a into u (4,).

    kt (4, n), xe (10) X*, ue (4) U*, we (3) omega* (the nominal, shifted or not); meas (10) the measured
    [p, v, q]; xi (3) the integral state (m s); omega_meas (3) the measured body rates (rad/s, body FLU)."""
    for i in range(6):
        ea[i] = meas[i] - xe[i]
    qdot = meas[6] * xe[6] + meas[7] * xe[7] + meas[8] * xe[8] + meas[9] * xe[9]
    sgn = -1.0 if qdot < 0.0 else 1.0
    for i in range(6, 10):
        ea[i] = sgn * meas[i] - xe[i]
    j = 10
    if integral:
        for i in range(3):
            ea[j + i] = xi[i]
        j += 3
    if rate_lag:
        for i in range(3):
            ea[j + i] = omega_meas[i] - we[i]
    u0, u1, u2, u3 = ue[0], ue[1], ue[2], ue[3]
    for i in range(kt.shape[1]):
        u0 -= kt[0, i] * ea[i]
        u1 -= kt[1, i] * ea[i]
        u2 -= kt[2, i] * ea[i]
        u3 -= kt[3, i] * ea[i]
    u[0], u[1], u[2], u[3] = u0, u1, u2, u3


def integrate_xi(xi, xi_before, ea, dt, limit, engage):
    """The integral block's step after a command: xi += dt e_p, each component clamped to +-limit (m s), xi's
    value before it into xi_before; not while ||e_p|| > engage (m; inf: always), integral separation.
    Returns whether xi was integrated."""
    if not math.sqrt(ea[0] * ea[0] + ea[1] * ea[1] + ea[2] * ea[2]) <= engage:
        return False
    for i in range(3):
        xi_before[i] = xi[i]
        xi[i] = min(max(xi[i] + dt * ea[i], -limit), limit)
    return True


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
        # the law's arrays: omega* (zeros without the rate-lag block), the hold's K, X_h, U_h (zeros: no hold)
        n = schedule.K.shape[2]
        self._w_s = schedule.omega_nom if schedule.omega_nom is not None else np.zeros((len(schedule), 3))
        h = self.hold
        self._hold_arrays = (h.K, h.x_ref, h.u_ref) if h is not None else (np.zeros((4, n)), np.zeros(10), np.zeros(4))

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

    def _law_nominal(self, t: float):
        """K, X*, U*, omega* at t (:func:`game_nominal`, unshifted) and whether the hold is in force."""
        s, hold = self.schedule, self.hold
        kt, xn, un, wn = np.empty(s.K.shape[1:]), np.empty(10), np.empty(4), np.empty(3)
        held = game_nominal(
            t, float(s.t[0]), s.dt, s.horizon, hold is not None, s.K, s.x_nom, s.u_nom, self._w_s,
            *self._hold_arrays, kt, xn, un, wn,
        )  # fmt: skip
        return kt, xn, un, wn, held

    def _shifted(self, xn, un, wn):
        """X*, U*, omega* shifted by the observer's estimate (:func:`shift_nominal`), or as they are."""
        obs = self.disturbance_observer
        if obs is None:
            return xn, un, wn
        xo, uo, wo = np.empty(10), np.empty(4), np.empty(3)
        shift_nominal(xn, un, wn, obs.d_hat_m_s2, obs.d_dot_hat_m_s3, xo, uo, wo)
        return xo, uo, wo

    def nominal(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """K (4, n), X* (10,), U* (4,) at t: the schedule's, or the hold's past the horizon; with a
        disturbance observer, X* and U* shifted by its current estimate (:func:`shift_nominal`)."""
        kt, xn, un, wn, _ = self._law_nominal(t)
        xe, ue, _ = self._shifted(xn, un, wn)
        return kt, xe, ue

    def error(self, t: float, p: np.ndarray, v: np.ndarray, q: np.ndarray) -> np.ndarray:
        """e = X - X*(t) with the measured q flipped to q*'s hemisphere, shape (10,)."""
        kt, xe, ue = self.nominal(t)
        ea, u = np.empty(10), np.empty(4)
        game_command(
            kt[:, :10], xe, ue, np.zeros(3), np.concatenate([p, v, q]).astype(float), self.xi, np.zeros(3),
            False, False, ea, u,
        )  # fmt: skip
        return ea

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
        cmd = self._command(t, p, v, q, omega)
        if obs is not None:
            obs.sent(t, cmd.tau, q)
        return cmd

    def _command(self, t, p, v, q, omega_meas) -> Command:
        """U = U* - K e_a (:func:`game_command`; e_a = e for a version-1 schedule), clipped when the controller
        has limits; then the integral block's anti-windup integration (:func:`integrate_xi`)."""
        aug = self.augmentation
        if aug.rate_lag and omega_meas is None:
            raise ValueError("this schedule models the rate-loop lag: the controller needs the measured body rates")
        kt, xn, un, wn, _ = self._law_nominal(t)
        xe, ue, we = self._shifted(xn, un, wn)
        ea, u = np.empty(kt.shape[1]), np.empty(4)
        omega_meas = np.zeros(3) if omega_meas is None else np.asarray(omega_meas, dtype=float)
        meas = np.concatenate([p, v, q]).astype(float)
        game_command(kt, xe, ue, we, meas, self.xi, omega_meas, aug.integral, aug.rate_lag, ea, u)
        self.last_error = ea[:10].copy()
        self.last_augmented_error = ea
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
            else:
                xi, before = self.xi.copy(), np.empty(3)
                engage = math.inf if self.integral_engage is None else self.integral_engage
                if integrate_xi(xi, before, ea, self.dt, self.integral_limit, engage):
                    self._xi_before, self.xi = before, xi
                else:
                    self.integrator_separated_count += 1  # integral separation: far from the curve, no integration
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
