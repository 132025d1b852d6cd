"""The simulated vehicle's own controllers: position hold, land descent, attitude, and what the rate loop is asked.

Paper frames throughout: ENU world, FLU body, quaternions (w, x, y, z) of
FLU in ENU, specific thrust ``tau`` in m/s^2, body rates in rad/s (FLU).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Optional

import numpy as np

from gameflight.config.vehicle_sim import VehicleSimOptions
from gameflight.core.quat import quat_to_rot, rot_to_quat, vee, yaw_of
from gameflight.core.state import Command, State
from gameflight.vehicle_sim.dialect import Role, Setpoint

__all__ = ["OnboardControl", "attitude_rates"]


def attitude_rates(q: np.ndarray, q_des: np.ndarray, gain_1_s: float) -> np.ndarray:
    """Body rates (FLU, rad/s, shape (3,)) towards an attitude: ``omega = -k e_R``,
    ``e_R = 1/2 vee(R_d^T R - R^T R_d)``.

    ``q`` and ``q_des`` are (w, x, y, z) of FLU in ENU; ``gain_1_s`` is k (1/s).
    """
    r = quat_to_rot(q)
    rd = quat_to_rot(q_des)
    e_r = 0.5 * vee(rd.T @ r - r.T @ rd)
    return -gain_1_s * e_r


def _idle() -> Command:
    return Command(tau=0.0, omega=np.zeros(3))


class OnboardControl:
    """The autopilot's own Hold/Land position controller and attitude controller.

    Parameters
    ----------
    options : :class:`VehicleSimOptions` (hold natural frequency, land speed, tilt limit, attitude gain)
    g : gravity, m/s^2
    initial : the state the hold point starts at (the vehicle holds where it boots)
    """

    def __init__(self, options: VehicleSimOptions, g: float, initial: State):
        self.options = options
        self.g = float(g)
        self.p_hold_enu = np.array(initial.p, dtype=float)  #: hold point, m, ENU
        self.yaw_hold_rad = float(yaw_of(initial.q))  #: held yaw, rad, ENU (from east, counter-clockwise)

    def hold_here(self, state: State) -> None:
        """Hold (or land) from where the vehicle is now, keeping its yaw."""
        self.p_hold_enu = state.p.copy()
        self.yaw_hold_rad = float(yaw_of(state.q))

    def actuator_command(
        self,
        *,
        role: Role,
        armed: bool,
        landed: bool,
        setpoint: Optional[Setpoint],
        state: State,
        omega_body_flu: np.ndarray,
        thrust_to_tau: Callable[[float], float],
    ) -> Command:
        """What the rate controller is asked for now (paper frames).

        In EXTERNAL with a setpoint: the setpoint's thrust through the true
        thrust model, and its body rates (or rates towards its attitude; an
        ignored yaw rate keeps the current one). In HOLD, LAND, or EXTERNAL
        before any setpoint: the position hold (a descent in LAND), idle on
        the ground. Disarmed or any other mode: idle.
        """
        if not armed:
            return _idle()
        if role == Role.EXTERNAL and setpoint is not None:
            if setpoint.climb_rate_m_s is not None:  # ArduCopter: thrust read as a climb rate
                tau = self.climb_rate_thrust(state, setpoint.climb_rate_m_s)
            else:
                tau = float(thrust_to_tau(setpoint.thrust_norm))
            if setpoint.level_hold:  # the stream timed out and the mode stays: level at the held yaw
                q_level = np.array([math.cos(0.5 * self.yaw_hold_rad), 0.0, 0.0, math.sin(0.5 * self.yaw_hold_rad)])
                return Command(tau=tau, omega=attitude_rates(state.q, q_level, self.options.attitude_gain_1_s))
            if setpoint.q_enu_flu is not None:
                return Command(
                    tau=tau, omega=attitude_rates(state.q, setpoint.q_enu_flu, self.options.attitude_gain_1_s)
                )
            omega = setpoint.omega_flu.copy()
            if setpoint.yaw_rate_ignored:  # PX4 makes yaw NaN: the current yaw rate is kept
                omega[2] = float(omega_body_flu[2])
            return Command(tau=tau, omega=omega)
        if role in (Role.HOLD, Role.LAND, Role.EXTERNAL):  # (EXTERNAL before any setpoint: hold)
            if landed:
                return _idle()  # idle on the ground
            return self.position_control(state, descend=(role == Role.LAND))
        return _idle()

    def climb_rate_thrust(self, st: State, climb_rate_m_s: float) -> float:
        """Specific thrust (m/s^2) of a climb-rate loop, ENU: ``tau = (g + 2 wn (vz_des - vz)) / R_33``."""
        wn = self.options.hold_natural_freq_rad_s
        a_z = max(self.g + 2.0 * wn * (float(climb_rate_m_s) - float(st.v[2])), 0.0)
        return a_z / max(float(quat_to_rot(st.q)[2, 2]), 0.3)

    def position_control(self, st: State, descend: bool) -> Command:
        """A PD position hold (or a constant-speed descent) on the plant, paper frames.

        ``a_des = wn^2 (p_hold - p) - 2 wn v + g e_z`` (critically damped; in
        Land the vertical part is ``2 wn (-v_land - v_z)``), tilt limited,
        thrust ``tau = a_des . z_B``, attitude from (a_des, yaw_hold), rates
        from :func:`attitude_rates`.
        """
        wn = self.options.hold_natural_freq_rad_s
        e = self.p_hold_enu - st.p
        a = wn * wn * e - 2.0 * wn * st.v
        if descend:
            a[2] = 2.0 * wn * (-self.options.land_speed_m_s - st.v[2])
        a[2] += self.g
        a[2] = max(a[2], 0.3 * self.g)
        tilt_max = math.radians(self.options.max_tilt_deg)
        horiz = math.hypot(a[0], a[1])
        if horiz > a[2] * math.tan(tilt_max):
            scale = a[2] * math.tan(tilt_max) / horiz
            a[0] *= scale
            a[1] *= scale
        z_des = a / np.linalg.norm(a)
        x_c = np.array([math.cos(self.yaw_hold_rad), math.sin(self.yaw_hold_rad), 0.0])
        y_des = np.cross(z_des, x_c)
        y_des /= np.linalg.norm(y_des)
        x_des = np.cross(y_des, z_des)
        q_des = rot_to_quat(np.column_stack([x_des, y_des, z_des]))
        r = quat_to_rot(st.q)
        tau = float(a @ r[:, 2])
        return Command(tau=max(tau, 0.0), omega=attitude_rates(st.q, q_des, self.options.attitude_gain_1_s))
