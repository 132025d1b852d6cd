"""The simulated vehicle's PX4 dialect: PX4's modes, parameters, offboard rules and setpoint reading.

- modes: OFFBOARD (external), AUTO.LOITER ("Hold"), AUTO.LAND; HEARTBEAT
  ``custom_mode = main << 16 | sub << 24`` (:mod:`gameflight.link.px4`);
- OFFBOARD is entered only while a setpoint stream of at least
  ``offboard_min_rate_hz`` (2 Hz) is alive (otherwise TEMPORARILY_REJECTED),
  arming in OFFBOARD likewise (DENIED unless forced), and it is lost after
  COM_OF_LOSS_T without a setpoint: the vehicle holds (COM_OBL_RC_ACT = 5);
- parameters MPC_THR_HOVER, COM_OF_LOSS_T, COM_OBL_RC_ACT, MPC_LAND_SPEED,
  MAV_SYS_ID; INT32 values sent bytewise in the float field, as PX4 does;
- SET_ATTITUDE_TARGET as PX4's ``mavlink_receiver`` reads it, plus a finiteness check.
"""

from __future__ import annotations

import math
from typing import Any, Optional

import numpy as np

from gameflight import frames
from gameflight.config.vehicle_sim import VehicleSimOptions
from gameflight.link import px4
from gameflight.vehicle_sim.dialect import Role, Setpoint, SimParam

__all__ = ["Px4SimDialect", "PX4"]


class Px4SimDialect:
    """PX4 behind :class:`gameflight.vehicle_sim.dialect.SimDialect`."""

    name = "PX4"
    autopilot = px4.MAV_AUTOPILOT_PX4
    mav_type = px4.MAV_TYPE_QUADROTOR
    boot_role = Role.HOLD
    stream_loss_role = Role.HOLD  # COM_OBL_RC_ACT = 5
    external_needs_stream = True
    arm_in_external_needs_stream = True  # "arming denied: offboard signal lost"
    stream_loss_timeout_param = "COM_OF_LOSS_T"
    hover_thrust_param = "MPC_THR_HOVER"

    _BY_ROLE = {Role.EXTERNAL: px4.OFFBOARD, Role.HOLD: px4.HOLD, Role.LAND: px4.LAND}
    _ROLES = {mode: role for role, mode in _BY_ROLE.items()}

    def mode_for(self, role: Role) -> px4.Px4Mode:
        return self._BY_ROLE[role]

    def role_of(self, mode: px4.Px4Mode) -> Role:
        return self._ROLES.get(mode, Role.OTHER)

    def mode_name(self, mode: px4.Px4Mode) -> str:
        return mode.name

    def heartbeat_custom_mode(self, mode: px4.Px4Mode) -> int:
        return mode.custom_mode

    def mode_from_command(self, param2: float, param3: float) -> px4.Px4Mode:
        """DO_SET_MODE: param2 = main mode, param3 = sub mode."""
        return px4.Px4Mode(int(round(param2)), int(round(param3)))

    def mode_from_custom_mode(self, custom_mode: int) -> px4.Px4Mode:
        return px4.Px4Mode.from_custom_mode(custom_mode)

    def parameters(self, options: VehicleSimOptions, hover_throttle: float) -> dict[str, SimParam]:
        return {
            "MPC_THR_HOVER": SimParam(options.reported_hover_throttle or hover_throttle),
            "COM_OF_LOSS_T": SimParam(options.com_of_loss_t_s),
            "COM_OBL_RC_ACT": SimParam(5, is_int=True),  # 5 = Hold (what this vehicle does)
            "MPC_LAND_SPEED": SimParam(options.land_speed_m_s),
            "MAV_SYS_ID": SimParam(options.system_id, is_int=True),
        }

    def param_type(self, param: SimParam) -> int:
        return px4.MAV_PARAM_TYPE_INT32 if param.is_int else px4.MAV_PARAM_TYPE_REAL32

    def param_wire_value(self, param: SimParam) -> float:
        """PX4 sends INT32 parameters bytewise in the float field."""
        return param.float_bits_of_int() if param.is_int else float(param.value)

    def read_attitude_target(self, msg: Any, now: float) -> Optional[Setpoint]:
        """SET_ATTITUDE_TARGET as PX4's mavlink_receiver, plus a finiteness check.

        ``attitude = !(mask & 128)``; ``rates = !(mask & 1) && !(mask & 2)``
        (the yaw bit alone keeps the current yaw rate); THROTTLE_IGNORE leaves
        thrust 0. A message with a non-finite field, a non-rotation
        quaternion on the attitude path, or with neither path, is rejected
        (None): it is no proof of life.
        """
        mask = int(msg.type_mask)
        values = [float(c) for c in msg.q] + [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust]
        if not all(math.isfinite(v) for v in values):
            return None
        use_attitude = not (mask & px4.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE)
        use_rates = not (mask & px4.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE) and not (
            mask & px4.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
        )
        q_enu_flu = None
        if use_attitude:
            q = np.array([float(c) for c in msg.q])
            n = float(np.linalg.norm(q))
            if n < 0.5:  # not a rotation: PX4 would publish garbage; refuse it
                return None
            q_enu_flu = frames.q_ned_frd_to_enu_flu(q / n)
        elif not use_rates:
            return None
        thrust = 0.0 if mask & px4.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE else float(np.clip(msg.thrust, 0.0, 1.0))
        omega_flu = (
            frames.frd_to_flu([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate]) if use_rates else None
        )
        return Setpoint(
            t=now,
            thrust_norm=thrust,
            omega_flu=omega_flu,
            yaw_rate_ignored=bool(mask & px4.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE),
            q_enu_flu=q_enu_flu,
            type_mask=mask,
        )

    def data_streams(self) -> dict[int, tuple[int, ...]]:
        """PX4 does not implement REQUEST_DATA_STREAM (SET_MESSAGE_INTERVAL only)."""
        return {}

    def timed_out_setpoint(self, last: Setpoint) -> Setpoint:
        """Never asked (PX4 leaves OFFBOARD on a setpoint loss)."""
        return last

    def autopilot_version(self) -> tuple[int, bytes, int]:
        version = (1 << 24) | (15 << 16) | (0 << 8) | 255  # reported as PX4 v1.15.0, official
        return version, b"gameflt\0", 0x6761_6D65_666C_7431


#: the PX4 dialect (stateless: one instance serves every vehicle)
PX4 = Px4SimDialect()
