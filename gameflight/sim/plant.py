"""The SITL plant: the paper's nonlinear model (eq. 1) integrated with fixed-step RK4.

State in the paper's frames (world z up, body z along the thrust; see
:mod:`gameflight.core.state`)::

    p' = v                                                       (1a)
    v' = -g z_W + (tau + tau_D) z_B(q) + a_D(t, v, q)            (1b)
    q' = 1/2 [Q^T; W](q) (omega + omega_D)                       (1c)

with the disturbance terms of :mod:`gameflight.sim.disturbances`. Options
(:class:`PlantConfig`), each off or at the paper's value by default:

- first-order lags of the body rates and of the thrust (the "internal
  dynamics" of the autopilot's inner loops)::

      omega_a' = (sat(omega_c) - omega_a) / T_omega,   tau_a' = (sat(tau_c) - tau_a) / T_tau

  integrated inside the same RK4 step (T = 0 means the actual value equals
  the saturated command);
- saturation from the vehicle file: tau clipped to ``vehicle.thrust.tau_limits(g)``
  and each body rate to ``+/- vehicle.max_body_rate_rad_s``; the time spent
  clipped is counted per channel (:attr:`Plant.saturation_time_s`);
- ground contact: the vehicle cannot sink below z = 0 (the vertical
  velocity is stopped, no bounce; horizontal motion is not restrained).

The command is held (zero-order hold) over each :meth:`Plant.step`, which
takes ``ceil(dt * physics_rate_hz)`` equal RK4 substeps and renormalises the
quaternion after every substep. The arithmetic is unrolled on Python floats:
for a 10-state system this is several times faster than small numpy arrays.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from gameflight.config.plant import PlantConfig
from gameflight.core.state import G_STANDARD, Command, State
from gameflight.sim.disturbances import Disturbance
from gameflight.config.vehicle import Vehicle

__all__ = ["PlantConfig", "Plant", "SATURATION_CHANNELS"]

#: Names of the saturation counters, in order.
SATURATION_CHANNELS = ("tau_low", "tau_high", "rate_x", "rate_y", "rate_z")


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
        gusts are realised beforehand, in :func:`~gameflight.sim.disturbances.build_disturbance`);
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
        self.g = float(g)
        self.vehicle = vehicle
        self.disturbance = disturbance if disturbance is not None else Disturbance()
        self.rng = rng
        self.t = 0.0
        q = np.asarray(initial.q, dtype=float)
        q = q / np.linalg.norm(q)
        # internal state: p(3), v(3), q(4), omega_a(3), tau_a  (tau_a starts at hover, omega_a at rest)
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
        self._setup_disturbance()
        if config.ground and self._x[2] < 0.0:
            self._x[2] = 0.0

    # ------------------------------------------------------------------ properties
    @property
    def state(self) -> State:
        x = self._x
        return State(p=np.array(x[0:3]), v=np.array(x[3:6]), q=np.array(x[6:10]))

    @property
    def x(self) -> np.ndarray:
        """The true state as one array X = [p, v, q], shape (10,) (a copy)."""
        return np.array(self._x[0:10])

    @property
    def omega_body(self) -> np.ndarray:
        b = self.disturbance.rate_bias_rad_s
        x = self._x
        return np.array([x[10] + b[0], x[11] + b[1], x[12] + b[2]])

    @property
    def tau_actual(self) -> float:
        return self._x[13] + self.disturbance.thrust_bias_m_s2

    @property
    def total_saturation_time_s(self) -> float:
        return float(sum(self.saturation_time_s.values()))

    def limits(self) -> tuple[Optional[tuple[float, float]], Optional[tuple[float, float, float]]]:
        """(tau_min, tau_max) in m/s^2 and the body-rate limits in rad/s, or None where unlimited."""
        return self._tau_lim, self._rate_lim

    # ------------------------------------------------------------------ internals
    def _setup_disturbance(self) -> None:
        d = self.disturbance
        self._drag = tuple(float(c) for c in d.drag_d_per_s) if d.has_drag else None
        self._wind = tuple(float(c) for c in d.wind_m_s)
        if d.gust is not None:
            self._gust = [
                [(float(d.gust.amp[i, k]), 2 * math.pi * float(d.gust.freq[k]), float(d.gust.phase[i, k]))
                 for k in range(len(d.gust.freq))]
                for i in range(3)
            ]
        else:
            self._gust = None
        self._tau_bias = float(d.thrust_bias_m_s2)
        self._rate_bias = tuple(float(c) for c in d.rate_bias_rad_s)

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
        h = dt / n

        cfg = self.config
        g = self.g
        t_w = cfg.rate_time_constant_s
        t_t = cfg.thrust_time_constant_s
        lag_w = t_w > 0.0
        lag_t = t_t > 0.0
        inv_w = 1.0 / t_w if lag_w else 0.0
        inv_t = 1.0 / t_t if lag_t else 0.0
        bx, by, bz = self._rate_bias
        tb = self._tau_bias
        drag = self._drag
        wind = self._wind
        gust = self._gust
        ground = cfg.ground
        sin = math.sin

        x = self._x
        if not lag_w:
            x[10], x[11], x[12] = wxc, wyc, wzc
        if not lag_t:
            x[13] = tau_c
        if not (lag_w or lag_t):
            self._x = self._rk4_held(x, n, h, tau_c + tb, wxc + bx, wyc + by, wzc + bz)
            self.t = self.t + dt
            return self.state

        def f(t, x):
            (px, py, pz, vx, vy, vz, qw, qx, qy, qz, wxa, wya, wza, taua) = x
            if lag_w:
                dwx, dwy, dwz = (wxc - wxa) * inv_w, (wyc - wya) * inv_w, (wzc - wza) * inv_w
            else:
                dwx = dwy = dwz = 0.0
            dtau = (tau_c - taua) * inv_t if lag_t else 0.0
            wx, wy, wz = wxa + bx, wya + by, wza + bz
            tau = taua + tb
            # z_B(q), third column of R(q)
            r02 = 2.0 * (qx * qz + qw * qy)
            r12 = 2.0 * (qy * qz - qw * qx)
            r22 = qw * qw - qx * qx - qy * qy + qz * qz
            ax = tau * r02
            ay = tau * r12
            az = tau * r22 - g
            if drag is not None:
                ux, uy, uz = vx - wind[0], vy - wind[1], vz - wind[2]
                if gust is not None:
                    for amp, om, ph in gust[0]:
                        ux -= amp * sin(om * t + ph)
                    for amp, om, ph in gust[1]:
                        uy -= amp * sin(om * t + ph)
                    for amp, om, ph in gust[2]:
                        uz -= amp * sin(om * t + ph)
                r00 = qw * qw + qx * qx - qy * qy - qz * qz
                r01 = 2.0 * (qx * qy - qw * qz)
                r10 = 2.0 * (qx * qy + qw * qz)
                r11 = qw * qw - qx * qx + qy * qy - qz * qz
                r20 = 2.0 * (qx * qz - qw * qy)
                r21 = 2.0 * (qy * qz + qw * qx)
                # body-frame air velocity R^T u, scaled by D, rotated back
                b0 = drag[0] * (r00 * ux + r10 * uy + r20 * uz)
                b1 = drag[1] * (r01 * ux + r11 * uy + r21 * uz)
                b2 = drag[2] * (r02 * ux + r12 * uy + r22 * uz)
                ax -= r00 * b0 + r01 * b1 + r02 * b2
                ay -= r10 * b0 + r11 * b1 + r12 * b2
                az -= r20 * b0 + r21 * b1 + r22 * b2
            return (
                vx, vy, vz, ax, ay, az,
                0.5 * (-qx * wx - qy * wy - qz * wz),
                0.5 * (qw * wx - qz * wy + qy * wz),
                0.5 * (qz * wx + qw * wy - qx * wz),
                0.5 * (-qy * wx + qx * wy + qw * wz),
                dwx, dwy, dwz, dtau,
            )

        t = self.t
        h2 = 0.5 * h
        h6 = h / 6.0
        rng14 = range(14)
        for _ in range(n):
            k1 = f(t, x)
            x2 = [x[i] + h2 * k1[i] for i in rng14]
            k2 = f(t + h2, x2)
            x3 = [x[i] + h2 * k2[i] for i in rng14]
            k3 = f(t + h2, x3)
            x4 = [x[i] + h * k3[i] for i in rng14]
            k4 = f(t + h, x4)
            x = [x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]) for i in rng14]
            qn = 1.0 / math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
            x[6] *= qn
            x[7] *= qn
            x[8] *= qn
            x[9] *= qn
            if ground and x[2] < 0.0:
                x[2] = 0.0
                if x[5] < 0.0:
                    x[5] = 0.0
            t += h
        self._x = x
        self.t = self.t + dt
        return self.state

    def _rk4_held(self, x: list, n: int, h: float, tau: float, wx: float, wy: float, wz: float) -> list:
        """RK4 substeps for a held thrust and body rate (no lags): the same scheme as the general
        path, with the constant input folded in and every stage on local floats."""
        g = self.g
        drag = self._drag
        wind = self._wind
        gust = self._gust
        ground = self.config.ground
        sin = math.sin
        ox, oy, oz = 0.5 * wx, 0.5 * wy, 0.5 * wz  # half body rates: q' = 1/2 [Q^T; W] omega

        def acc(t, vx, vy, vz, qw, qx, qy, qz):
            r02 = 2.0 * (qx * qz + qw * qy)
            r12 = 2.0 * (qy * qz - qw * qx)
            r22 = qw * qw - qx * qx - qy * qy + qz * qz
            ax = tau * r02
            ay = tau * r12
            az = tau * r22 - g
            if drag is not None:
                ux, uy, uz = vx - wind[0], vy - wind[1], vz - wind[2]
                if gust is not None:
                    for amp, om, ph in gust[0]:
                        ux -= amp * sin(om * t + ph)
                    for amp, om, ph in gust[1]:
                        uy -= amp * sin(om * t + ph)
                    for amp, om, ph in gust[2]:
                        uz -= amp * sin(om * t + ph)
                r00 = qw * qw + qx * qx - qy * qy - qz * qz
                r01 = 2.0 * (qx * qy - qw * qz)
                r10 = 2.0 * (qx * qy + qw * qz)
                r11 = qw * qw - qx * qx + qy * qy - qz * qz
                r20 = 2.0 * (qx * qz - qw * qy)
                r21 = 2.0 * (qy * qz + qw * qx)
                b0 = drag[0] * (r00 * ux + r10 * uy + r20 * uz)
                b1 = drag[1] * (r01 * ux + r11 * uy + r21 * uz)
                b2 = drag[2] * (r02 * ux + r12 * uy + r22 * uz)
                ax -= r00 * b0 + r01 * b1 + r02 * b2
                ay -= r10 * b0 + r11 * b1 + r12 * b2
                az -= r20 * b0 + r21 * b1 + r22 * b2
            return ax, ay, az

        px, py, pz, vx, vy, vz, qw, qx, qy, qz = x[0:10]
        t = self.t
        h2 = 0.5 * h
        h6 = h / 6.0
        for _ in range(n):
            # stage 1
            a1x, a1y, a1z = acc(t, vx, vy, vz, qw, qx, qy, qz)
            d1w = -qx * ox - qy * oy - qz * oz
            d1x = qw * ox - qz * oy + qy * oz
            d1y = qz * ox + qw * oy - qx * oz
            d1z = -qy * ox + qx * oy + qw * oz
            # stage 2
            v2x, v2y, v2z = vx + h2 * a1x, vy + h2 * a1y, vz + h2 * a1z
            q2w, q2x, q2y, q2z = qw + h2 * d1w, qx + h2 * d1x, qy + h2 * d1y, qz + h2 * d1z
            a2x, a2y, a2z = acc(t + h2, v2x, v2y, v2z, q2w, q2x, q2y, q2z)
            d2w = -q2x * ox - q2y * oy - q2z * oz
            d2x = q2w * ox - q2z * oy + q2y * oz
            d2y = q2z * ox + q2w * oy - q2x * oz
            d2z = -q2y * ox + q2x * oy + q2w * oz
            # stage 3
            v3x, v3y, v3z = vx + h2 * a2x, vy + h2 * a2y, vz + h2 * a2z
            q3w, q3x, q3y, q3z = qw + h2 * d2w, qx + h2 * d2x, qy + h2 * d2y, qz + h2 * d2z
            a3x, a3y, a3z = acc(t + h2, v3x, v3y, v3z, q3w, q3x, q3y, q3z)
            d3w = -q3x * ox - q3y * oy - q3z * oz
            d3x = q3w * ox - q3z * oy + q3y * oz
            d3y = q3z * ox + q3w * oy - q3x * oz
            d3z = -q3y * ox + q3x * oy + q3w * oz
            # stage 4
            v4x, v4y, v4z = vx + h * a3x, vy + h * a3y, vz + h * a3z
            q4w, q4x, q4y, q4z = qw + h * d3w, qx + h * d3x, qy + h * d3y, qz + h * d3z
            a4x, a4y, a4z = acc(t + h, v4x, v4y, v4z, q4w, q4x, q4y, q4z)
            d4w = -q4x * ox - q4y * oy - q4z * oz
            d4x = q4w * ox - q4z * oy + q4y * oz
            d4y = q4z * ox + q4w * oy - q4x * oz
            d4z = -q4y * ox + q4x * oy + q4w * oz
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
        return [px, py, pz, vx, vy, vz, qw, qx, qy, qz] + x[10:14]
