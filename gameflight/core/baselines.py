"""Baseline trackers with the game controller's interface, for comparison in the same plant.

Both read the flat feed-forward from the schedule (``x_nom``, ``u_nom``: p*, v*,
q*, tau*, w*), never its gains, and return a :class:`Command` of specific
thrust (m/s^2) and body rates (rad/s, body FLU), paper frames:

- :class:`GeometricController`: geometric tracking on SO(3) with body-rate
  output (Lee, Leok and McClamroch, CDC 2010, as used by Faessler et al. 2018
  and mavros_controllers): PD on position to a desired specific force, the
  attitude error to rates, plus the nominal rates;
- :class:`CascadeController`: a PX4-style cascade (mc_pos_control and
  mc_att_control): P on position to a velocity set-point, PID on velocity to an
  acceleration / thrust vector, the quaternion attitude error times a P gain to
  the rate set-point. PX4's rate PID is the autopilot's inner loop, which the
  plant represents by its (optional) body-rate lag.

The nominal specific force ``f* = tau* z_B(q*)`` already contains gravity
(``a* = f* - g z_W``), so both controllers form ``f = f* + (feedback)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gameflight.core.quat import quat_conj, quat_mul, quat_to_rot, rot_to_quat, vee, yaw_of, z_body
from gameflight.core.schedule import Schedule
from gameflight.core.state import OMEGA, TAU, Command, P, Q, V

__all__ = ["GeometricGains", "GeometricController", "CascadeGains", "CascadeController", "attitude_from_force"]


def attitude_from_force(f: np.ndarray, yaw: float) -> np.ndarray:
    """R_des (3, 3) with z_B along the specific force f (world) and heading yaw (eqs. 4-8 of the paper)."""
    n = float(np.linalg.norm(f))
    z_b = f / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])
    y_c = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    x_b = np.cross(y_c, z_b)
    nx = float(np.linalg.norm(x_b))
    x_b = x_b / nx if nx > 1e-9 else np.array([math.cos(yaw), math.sin(yaw), 0.0])
    y_b = np.cross(z_b, x_b)
    return np.column_stack([x_b, y_b, z_b])


@dataclass(frozen=True)
class GeometricGains:
    """Gains of :class:`GeometricController` (per world axis for position, per body axis for attitude)."""

    kp: tuple[float, float, float] = (4.0, 4.0, 6.0)  #: 1/s^2, position
    kv: tuple[float, float, float] = (3.0, 3.0, 4.0)  #: 1/s, velocity
    kr: tuple[float, float, float] = (8.0, 8.0, 4.0)  #: 1/s, attitude error to rate


class GeometricController:
    """Lee et al. (2010) geometric tracking with body-rate output.

    ``f = f* + Kp (p* - p) + Kv (v* - v)``, ``tau = f . z_B(q)``,
    ``R_d`` from f and psi*, ``e_R = 1/2 vee(R_d^T R - R^T R_d)``,
    ``omega = R^T R_d w* - K_R e_R``.
    """

    name = "geometric"

    def __init__(self, schedule: Schedule, gains: GeometricGains = GeometricGains()):
        self.schedule = schedule
        self.gains = gains
        self._kp = np.asarray(gains.kp)
        self._kv = np.asarray(gains.kv)
        self._kr = np.asarray(gains.kr)

    def reset(self) -> None:
        pass

    def command(self, t: float, p: np.ndarray, v: np.ndarray, q: np.ndarray) -> Command:
        _, x_nom, u_nom = self.schedule.at(t)
        q_ref = x_nom[Q]
        f = u_nom[TAU] * z_body(q_ref) + self._kp * (x_nom[P] - p) + self._kv * (x_nom[V] - v)
        r = quat_to_rot(q)
        tau = float(f @ r[:, 2])
        r_d = attitude_from_force(f, float(yaw_of(q_ref)))
        e_r = vee(r_d.T @ r - r.T @ r_d)  # 1/2 vee(.) (vee takes the skew part with the 1/2)
        omega = r.T @ r_d @ u_nom[OMEGA] - self._kr * e_r
        return Command(tau=tau, omega=omega)


@dataclass(frozen=True)
class CascadeGains:
    """PX4-like gains (defaults near PX4's MPC_* / MC_* parameters of a small quad)."""

    pos_p: tuple[float, float, float] = (0.95, 0.95, 1.0)  #: 1/s, MPC_XY_P, MPC_Z_P
    vel_p: tuple[float, float, float] = (1.8, 1.8, 4.0)  #: 1/s, MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC
    vel_i: tuple[float, float, float] = (0.4, 0.4, 2.0)  #: 1/s^2, MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC
    vel_d: tuple[float, float, float] = (0.2, 0.2, 0.0)  #: -, MPC_XY_VEL_D_ACC, MPC_Z_VEL_D_ACC
    att_p: tuple[float, float, float] = (6.5, 6.5, 2.8)  #: 1/s, MC_ROLL_P, MC_PITCH_P, MC_YAW_P
    max_vel_m_s: float = 12.0  #: velocity set-point limit (MPC_XY_VEL_MAX-like)
    max_int_m_s2: float = 3.0  #: anti-windup bound of the integral term


class CascadeController:
    """P position -> PID velocity -> attitude P -> body-rate set-point (PX4 style).

    ``v_sp = v* + Kp_pos (p* - p)``;
    ``f = f* + Kp_v (v_sp - v) + Ki_v int(v_sp - v) dt - Kd_v dv/dt``;
    ``tau = f . z_B(q)``; attitude error ``q_e = q^-1 (x) q_d`` and
    ``omega = 2 Kp_att sign(q_e,w) q_e,xyz + R^T R_d w*``.
    The velocity derivative is the finite difference of the measured velocity
    between calls (PX4 uses its acceleration estimate).
    """

    name = "cascade"

    def __init__(self, schedule: Schedule, gains: CascadeGains = CascadeGains()):
        self.schedule = schedule
        self.gains = gains
        self._g = {k: np.asarray(getattr(gains, k)) for k in ("pos_p", "vel_p", "vel_i", "vel_d", "att_p")}
        self.reset()

    def reset(self) -> None:
        self._integral = np.zeros(3)
        self._last_t: float | None = None
        self._last_v: np.ndarray | None = None

    def command(self, t: float, p: np.ndarray, v: np.ndarray, q: np.ndarray) -> Command:
        g = self._g
        _, x_nom, u_nom = self.schedule.at(t)
        q_ref = x_nom[Q]
        v_sp = x_nom[V] + g["pos_p"] * (x_nom[P] - p)
        speed = float(np.linalg.norm(v_sp))
        if speed > self.gains.max_vel_m_s:
            v_sp = v_sp * (self.gains.max_vel_m_s / speed)
        e_v = v_sp - v
        dv = np.zeros(3)
        if self._last_t is not None and t > self._last_t:
            h = t - self._last_t
            self._integral = np.clip(
                self._integral + g["vel_i"] * e_v * h, -self.gains.max_int_m_s2, self.gains.max_int_m_s2
            )
            dv = (np.asarray(v) - self._last_v) / h
        self._last_t, self._last_v = t, np.array(v, dtype=float)
        f = u_nom[TAU] * z_body(q_ref) + g["vel_p"] * e_v + self._integral - g["vel_d"] * dv
        r = quat_to_rot(q)
        tau = float(f @ r[:, 2])
        r_d = attitude_from_force(f, float(yaw_of(q_ref)))
        q_d = rot_to_quat(r_d)
        q_e = quat_mul(quat_conj(q), q_d)
        omega = 2.0 * g["att_p"] * math.copysign(1.0, q_e[0]) * q_e[1:4] + r.T @ r_d @ u_nom[OMEGA]
        return Command(tau=tau, omega=omega)
