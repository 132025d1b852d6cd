"""Encoding of the simulated vehicle's telemetry: the paper's frames in, MAVLink's NED/FRD out.

Every frame conversion goes through :mod:`gameflight.frames`; the
autopilot-specific fields (HEARTBEAT autopilot and custom_mode,
AUTOPILOT_VERSION) come from the dialect.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from gameflight import frames
from gameflight.config.vehicle_sim import VehicleSimOptions
from gameflight.core.state import State
from gameflight.link import px4
from gameflight.vehicle_sim.dialect import Role, Setpoint, SimDialect

__all__ = ["Snapshot", "TelemetryEncoder", "STREAMABLE"]

#: messages whose rate MAV_CMD_SET_MESSAGE_INTERVAL can set
STREAMABLE = (
    px4.MSG_ID_HEARTBEAT,
    px4.MSG_ID_SYS_STATUS,
    px4.MSG_ID_ATTITUDE,
    px4.MSG_ID_ATTITUDE_QUATERNION,
    px4.MSG_ID_LOCAL_POSITION_NED,
    px4.MSG_ID_ATTITUDE_TARGET,
    px4.MSG_ID_HOME_POSITION,
    px4.MSG_ID_EXTENDED_SYS_STATE,
    px4.MSG_ID_ODOMETRY,
)


@dataclass(frozen=True)
class Snapshot:
    """What telemetry reports of the vehicle at one instant (paper frames)."""

    state: State  #: true state: p (m, ENU), v (m/s, ENU), q (w, x, y, z, FLU in ENU)
    omega_flu: np.ndarray  #: actual body rates, rad/s, FLU
    armed: bool
    mode: Hashable  #: the dialect's mode
    landed: bool
    setpoint: Optional[Setpoint]


class TelemetryEncoder:
    """Encodes telemetry messages with a pymavlink ``MAVLink`` object (``mav.<name>_encode``); the caller sends them.

    Parameters
    ----------
    mav : pymavlink ``MAVLink`` (its source ids are the vehicle's)
    dialect : :class:`SimDialect`
    options : :class:`VehicleSimOptions` (home position)
    """

    def __init__(self, mav: Any, dialect: SimDialect, options: VehicleSimOptions):
        self.mav, self.dialect, self.options = mav, dialect, options

    def heartbeat(self, snap: Snapshot):
        """HEARTBEAT: base_mode CUSTOM_MODE_ENABLED (| SAFETY_ARMED), the dialect's custom_mode, STANDBY or ACTIVE."""
        d = self.dialect
        base = px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (px4.MAV_MODE_FLAG_SAFETY_ARMED if snap.armed else 0)
        status = px4.MAV_STATE_ACTIVE if snap.armed else px4.MAV_STATE_STANDBY
        return self.mav.heartbeat_encode(d.mav_type, d.autopilot, base, d.heartbeat_custom_mode(snap.mode), status, 3)

    def encode(self, msg_id: int, now: float, snap: Snapshot):
        """Encode one telemetry message at ``now`` (s since boot); None when this vehicle cannot produce it."""
        mav = self.mav
        o = self.options
        st = snap.state
        t_ms = int(now * 1000.0) & 0xFFFFFFFF
        if msg_id == px4.MSG_ID_HEARTBEAT:
            return self.heartbeat(snap)
        q_ned_frd = frames.q_enu_flu_to_ned_frd(st.q)  # continuous in time, as the plant's q
        omega_frd = frames.flu_to_frd(snap.omega_flu)
        if msg_id == px4.MSG_ID_ATTITUDE_QUATERNION:
            w, x, y, z = (float(c) for c in q_ned_frd)
            return mav.attitude_quaternion_encode(
                t_ms, w, x, y, z, *(float(c) for c in omega_frd), [0.0, 0.0, 0.0, 0.0]
            )
        if msg_id == px4.MSG_ID_ATTITUDE:
            roll, pitch, yaw = frames.euler_ned_frd(q_ned_frd)
            return mav.attitude_encode(t_ms, float(roll), float(pitch), float(yaw), *(float(c) for c in omega_frd))
        p_ned = frames.enu_to_ned(st.p)
        v_ned = frames.enu_to_ned(st.v)
        if msg_id == px4.MSG_ID_LOCAL_POSITION_NED:
            return mav.local_position_ned_encode(t_ms, *(float(c) for c in p_ned), *(float(c) for c in v_ned))
        if msg_id == px4.MSG_ID_ODOMETRY:
            nan21 = [math.nan] * 21
            return mav.odometry_encode(
                int(now * 1e6),
                px4.MAV_FRAME_LOCAL_NED,
                px4.MAV_FRAME_LOCAL_NED,  # PX4's EKF2 odometry: velocity in NED
                *(float(c) for c in p_ned),
                [float(c) for c in q_ned_frd],
                *(float(c) for c in v_ned),
                *(float(c) for c in omega_frd),
                nan21,
                nan21,
                0,
                px4.MAV_ESTIMATOR_TYPE_AUTOPILOT,
                100,
            )
        if msg_id == px4.MSG_ID_EXTENDED_SYS_STATE:
            if snap.landed:
                landed = px4.MAV_LANDED_STATE_ON_GROUND
            elif self.dialect.role_of(snap.mode) == Role.LAND:
                landed = px4.MAV_LANDED_STATE_LANDING
            else:
                landed = px4.MAV_LANDED_STATE_IN_AIR
            return mav.extended_sys_state_encode(px4.MAV_VTOL_STATE_UNDEFINED, landed)
        if msg_id == px4.MSG_ID_SYS_STATUS:
            return mav.sys_status_encode(0, 0, 0, 100, 16200, -1, 100, 0, 0, 0, 0, 0, 0)
        if msg_id == px4.MSG_ID_HOME_POSITION:
            return mav.home_position_encode(
                int(round(o.home_lat_deg * 1e7)),
                int(round(o.home_lon_deg * 1e7)),
                int(round(o.home_alt_m * 1000.0)),
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                int(now * 1e6),
            )
        if msg_id == px4.MSG_ID_ATTITUDE_TARGET:
            sp = snap.setpoint
            if sp is None:
                return None
            rates_frd = frames.flu_to_frd(sp.omega_flu) if sp.omega_flu is not None else np.zeros(3)
            q_sp = frames.q_enu_flu_to_ned_frd(sp.q_enu_flu) if sp.q_enu_flu is not None else np.array([1.0, 0, 0, 0])
            return mav.attitude_target_encode(
                t_ms, sp.type_mask, [float(c) for c in q_sp], *(float(c) for c in rates_frd), float(sp.thrust_norm)
            )
        if msg_id == px4.MSG_ID_AUTOPILOT_VERSION:
            caps = (
                px4.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | px4.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | px4.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | px4.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            )
            version, custom_bytes, uid = self.dialect.autopilot_version()
            custom = list(custom_bytes)
            return mav.autopilot_version_encode(caps, version, version, 0, 0, custom, custom, [0] * 8, 0, 0, uid)
        return None
