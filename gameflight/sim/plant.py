"""The SITL plant: the paper's nonlinear model (eq. 1) integrated with fixed-step RK4.

The right-hand side of eq. (1), with its disturbance terms, is
:class:`gameflight.core.dynamics.Dynamics` (written once, in core); this
module integrates it with the parts of a simulated vehicle that are not the
paper's model. Options (:class:`PlantConfig`), each off or at the paper's
value by default:

- first-order lags of the body rates and of the thrust (the "internal
  dynamics" of the autopilot's inner loops)::

      omega_a' = (sat(omega_c) - omega_a) / T_omega,   tau_a' = (sat(tau_c) - tau_a) / T_tau

  integrated inside the same RK4 step (T = 0 means the actual value equals
  the saturated command; T_omega may differ per body axis: ``rate_time_constant_s: [x, y, z]``);
- saturation from the vehicle file: tau clipped to ``vehicle.thrust.tau_limits(g)``
  and each body rate to ``+/- vehicle.max_body_rate_rad_s``; the time spent
  clipped is counted per channel (:attr:`Plant.saturation_time_s`);
- ground contact: the vehicle cannot sink below z = 0 (the vertical
  velocity is stopped, no bounce; horizontal motion is not restrained).

The command is held (zero-order hold) over each :meth:`Plant.step`, which
takes ``ceil(dt * physics_rate_hz)`` equal RK4 substeps and renormalises the
quaternion after every substep. The stages are unrolled on Python floats
(the layout of :mod:`gameflight.core.state`: p, v, q, then the actual body
rate omega_a and thrust tau_a): for a 10-state system this is several times
faster than small numpy arrays.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from gameflight.config.plant import PlantConfig
from gameflight.config.vehicle import Vehicle
from gameflight.core.dynamics import Disturbance, Dynamics
from gameflight.core.state import G_STANDARD, N_STATE, Command, P, Q, State, V

__all__ = ["PlantConfig", "Plant", "SATURATION_CHANNELS"]

#: Names of the saturation counters, in order.
SATURATION_CHANNELS = ("tau_low", "tau_high", "rate_x", "rate_y", "rate_z")
#: the plant's internal state after X (N_STATE numbers): omega_a at _WX.._WX+2, tau_a at _TAU
_WX = N_STATE
_TAU = N_STATE + 3


class Plant:
    """The simulated multicopter of eq. (1).

    Parameters
    ----------
    config : plant options.
    initial : initial state (paper frames); the quaternion is normalised.
    g : gravity, m/s^2.
    vehicle : source of the saturation limits; None means no limits.
    disturbance : the disturbance terms; None means none.
    rng : Generator reserved for stochastic plant terms (the disturbance's
        gusts are realised beforehand, by :meth:`~gameflight.config.disturbance.DisturbanceConfig.build`);
        stored as :attr:`rng`.

    Attributes
    ----------
    t : float, s since the start.
    state : :class:`State`, the true state.
    omega_body : (3,) actual body rate (after lag, saturation and disturbance), rad/s, body FLU.
    tau_actual : actual specific thrust including the thrust bias, m/s^2.
    saturation_time_s : dict channel -> s spent clipped (channels in :data:`SATURATION_CHANNELS`).
    saturated : tuple of bools, the channels clipped during the last step.
    """

    def __init__(
        self,
        config: PlantConfig,
        initial: State,
        *,
        g: float = G_STANDARD,
        vehicle: Vehicle | None = None,
        disturbance: Disturbance | None = None,
        rng: np.random.Generator | None = None,
    ):
        self.config = config
        self._rate_tc = config.rate_time_constants_xyz()  #: rate lag per body axis (x, y, z), s
        self.g = float(g)
        self.vehicle = vehicle
        self.disturbance = disturbance if disturbance is not None else Disturbance()
        self.rng = rng
        self.t = 0.0
        q = np.asarray(initial.q, dtype=float)
        q = q / np.linalg.norm(q)
        # internal state: X = [p, v, q] (core.state layout), then omega_a (3) and tau_a
        # (omega_a starts at rest, tau_a at hover)
        self._x = [float(c) for c in np.concatenate([initial.p, initial.v, q])] + [0.0, 0.0, 0.0, self.g]
        if vehicle is not None and config.saturate:
            lo, hi = vehicle.thrust.tau_limits(self.g)
            self._tau_lim: Optional[tuple[float, float]] = (float(lo), float(hi))
            self._rate_lim: Optional[tuple[float, float, float]] = tuple(float(r) for r in vehicle.max_body_rate_rad_s)
        else:
            self._tau_lim = None
            self._rate_lim = None
        self.saturation_time_s = {name: 0.0 for name in SATURATION_CHANNELS}
        self.saturated = (False,) * len(SATURATION_CHANNELS)
        self.dynamics = Dynamics(self.g, self.disturbance)
        if config.ground and self._x[2] < 0.0:
            self._x[2] = 0.0

    # ------------------------------------------------------------------ properties
    @property
    def state(self) -> State:
        x = self._x
        return State(p=np.array(x[P]), v=np.array(x[V]), q=np.array(x[Q]))

    @property
    def x(self) -> np.ndarray:
        """The true state as one array X = [p, v, q], shape (10,) (a copy)."""
        return np.array(self._x[:N_STATE])

    @property
    def internal_state(self) -> list[float]:
        """The integrator's state [p, v, q, omega_a, tau_a] (14 floats, a copy), for the compiled engine."""
        return list(self._x)

    @property
    def omega_body(self) -> np.ndarray:
        b = self.disturbance.rate_bias_rad_s
        x = self._x
        return np.array([x[_WX] + b[0], x[_WX + 1] + b[1], x[_WX + 2] + b[2]])

    @property
    def tau_actual(self) -> float:
        return self._x[_TAU] + self.disturbance.thrust_bias_m_s2

    @property
    def total_saturation_time_s(self) -> float:
        return float(sum(self.saturation_time_s.values()))

    def limits(self) -> tuple[Optional[tuple[float, float]], Optional[tuple[float, float, float]]]:
        """(tau_min, tau_max) in m/s^2 and the body-rate limits in rad/s, or None where unlimited."""
        return self._tau_lim, self._rate_lim

    # ------------------------------------------------------------------ internals
    def clip(self, command: Command) -> tuple[float, float, float, float, tuple[bool, ...]]:
        """The command after the vehicle's limits: (tau, wx, wy, wz, flags per saturation channel)."""
        tau = float(command.tau)
        w = command.omega
        wx, wy, wz = float(w[0]), float(w[1]), float(w[2])
        flags = [False] * 5
        if self._tau_lim is not None:
            lo, hi = self._tau_lim
            if tau < lo:
                tau, flags[0] = lo, True
            elif tau > hi:
                tau, flags[1] = hi, True
        if self._rate_lim is not None:
            rx, ry, rz = self._rate_lim
            if wx > rx or wx < -rx:
                wx, flags[2] = math.copysign(rx, wx), True
            if wy > ry or wy < -ry:
                wy, flags[3] = math.copysign(ry, wy), True
            if wz > rz or wz < -rz:
                wz, flags[4] = math.copysign(rz, wz), True
        return tau, wx, wy, wz, tuple(flags)

    # ------------------------------------------------------------------ stepping
    def step(self, command: Command, dt: float) -> State:
        """Hold ``command`` for ``dt`` seconds and integrate eq. (1); returns the new true state.

        ``ceil(dt * physics_rate_hz)`` equal RK4 substeps, quaternion
        renormalised after each, ground contact applied after each.
        """
        dt = float(dt)
        if not dt > 0.0:
            return self.state
        tau_c, wxc, wyc, wzc, flags = self.clip(command)
        for name, hit in zip(SATURATION_CHANNELS, flags):
            if hit:
                self.saturation_time_s[name] += dt
        self.saturated = flags
        n = max(1, math.ceil(dt * self.config.physics_rate_hz - 1e-9))
        self._x = self._rk4(self._x, n, dt / n, tau_c, wxc, wyc, wzc)
        self.t = self.t + dt
        return self.state

    def _rk4(self, x: list, n: int, h: float, tau_c: float, wxc: float, wyc: float, wzc: float) -> list:
        """``n`` RK4 substeps of length ``h`` of eq. (1) (:attr:`dynamics`) and the actuator lags.

        The lags are linear with a held input, so their stage values are
        computed alongside; without a lag the actual value is the command.
        """
        cfg = self.config
        rhs = self.dynamics.rhs
        t_wx, t_wy, t_wz = self._rate_tc
        t_t = cfg.thrust_time_constant_s
        lag_w = t_wx > 0.0 or t_wy > 0.0 or t_wz > 0.0
        lag_t = t_t > 0.0
        # per axis; an axis without a lag has inv 0 and starts at its command, so it stays there
        inv_x = 1.0 / t_wx if t_wx > 0.0 else 0.0
        inv_y = 1.0 / t_wy if t_wy > 0.0 else 0.0
        inv_z = 1.0 / t_wz if t_wz > 0.0 else 0.0
        inv_t = 1.0 / t_t if lag_t else 0.0
        ground = cfg.ground
        px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, ta = x
        if not t_wx > 0.0:
            wx = wxc
        if not t_wy > 0.0:
            wy = wyc
        if not t_wz > 0.0:
            wz = wzc
        if not lag_t:
            ta = tau_c
        # stage values of the actuators; constant (the command) without lags
        wx2 = wx3 = wx4 = wx
        wy2 = wy3 = wy4 = wy
        wz2 = wz3 = wz4 = wz
        ta2 = ta3 = ta4 = ta
        t = self.t
        h2 = 0.5 * h
        h6 = h / 6.0
        for _ in range(n):
            if lag_w:
                e1x, e1y, e1z = (wxc - wx) * inv_x, (wyc - wy) * inv_y, (wzc - wz) * inv_z
                wx2, wy2, wz2 = wx + h2 * e1x, wy + h2 * e1y, wz + h2 * e1z
                e2x, e2y, e2z = (wxc - wx2) * inv_x, (wyc - wy2) * inv_y, (wzc - wz2) * inv_z
                wx3, wy3, wz3 = wx + h2 * e2x, wy + h2 * e2y, wz + h2 * e2z
                e3x, e3y, e3z = (wxc - wx3) * inv_x, (wyc - wy3) * inv_y, (wzc - wz3) * inv_z
                wx4, wy4, wz4 = wx + h * e3x, wy + h * e3y, wz + h * e3z
            if lag_t:
                f1 = (tau_c - ta) * inv_t
                ta2 = ta + h2 * f1
                f2 = (tau_c - ta2) * inv_t
                ta3 = ta + h2 * f2
                f3 = (tau_c - ta3) * inv_t
                ta4 = ta + h * f3
            # stage 1
            a1x, a1y, a1z, d1w, d1x, d1y, d1z = rhs(t, vx, vy, vz, qw, qx, qy, qz, ta, wx, wy, wz)
            # stage 2
            v2x, v2y, v2z = vx + h2 * a1x, vy + h2 * a1y, vz + h2 * a1z
            a2x, a2y, a2z, d2w, d2x, d2y, d2z = rhs(
                t + h2, v2x, v2y, v2z, qw + h2 * d1w, qx + h2 * d1x, qy + h2 * d1y, qz + h2 * d1z, ta2, wx2, wy2, wz2
            )
            # stage 3
            v3x, v3y, v3z = vx + h2 * a2x, vy + h2 * a2y, vz + h2 * a2z
            a3x, a3y, a3z, d3w, d3x, d3y, d3z = rhs(
                t + h2, v3x, v3y, v3z, qw + h2 * d2w, qx + h2 * d2x, qy + h2 * d2y, qz + h2 * d2z, ta3, wx3, wy3, wz3
            )
            # stage 4
            v4x, v4y, v4z = vx + h * a3x, vy + h * a3y, vz + h * a3z
            a4x, a4y, a4z, d4w, d4x, d4y, d4z = rhs(
                t + h, v4x, v4y, v4z, qw + h * d3w, qx + h * d3x, qy + h * d3y, qz + h * d3z, ta4, wx4, wy4, wz4
            )
            # combine (p' = v at each stage)
            px += h6 * (vx + 2.0 * (v2x + v3x) + v4x)
            py += h6 * (vy + 2.0 * (v2y + v3y) + v4y)
            pz += h6 * (vz + 2.0 * (v2z + v3z) + v4z)
            vx += h6 * (a1x + 2.0 * (a2x + a3x) + a4x)
            vy += h6 * (a1y + 2.0 * (a2y + a3y) + a4y)
            vz += h6 * (a1z + 2.0 * (a2z + a3z) + a4z)
            qw += h6 * (d1w + 2.0 * (d2w + d3w) + d4w)
            qx += h6 * (d1x + 2.0 * (d2x + d3x) + d4x)
            qy += h6 * (d1y + 2.0 * (d2y + d3y) + d4y)
            qz += h6 * (d1z + 2.0 * (d2z + d3z) + d4z)
            if lag_w:
                e4x, e4y, e4z = (wxc - wx4) * inv_x, (wyc - wy4) * inv_y, (wzc - wz4) * inv_z
                wx += h6 * (e1x + 2.0 * (e2x + e3x) + e4x)
                wy += h6 * (e1y + 2.0 * (e2y + e3y) + e4y)
                wz += h6 * (e1z + 2.0 * (e2z + e3z) + e4z)
            if lag_t:
                f4 = (tau_c - ta4) * inv_t
                ta += h6 * (f1 + 2.0 * (f2 + f3) + f4)
            qn = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
            qw *= qn
            qx *= qn
            qy *= qn
            qz *= qn
            if ground and pz < 0.0:
                pz = 0.0
                if vz < 0.0:
                    vz = 0.0
            t += h
        return [px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, ta]
