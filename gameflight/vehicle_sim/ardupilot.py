"""The simulated vehicle's ArduCopter dialect: its modes, parameters, GUIDED rules and setpoint reading.

Written from ArduCopter's own code (``GCS_Mavlink.cpp::handle_message_set_attitude_target``,
``mode_guided.cpp::angle_control_run``, ``mode.h``; see :mod:`gameflight.link.ardupilot`):

- HEARTBEAT autopilot MAV_AUTOPILOT_ARDUPILOTMEGA (3), custom_mode the mode
  number: GUIDED 4 (external), LOITER 5 and BRAKE 17 (hold; it boots in
  LOITER), LAND 9; any other number is refused (DENIED). DO_SET_MODE:
  param2 is the mode number; SET_MODE: custom_mode;
- GUIDED needs no setpoint stream to be entered or armed in (it starts in
  position control: the vehicle holds until the first SET_ATTITUDE_TARGET);
- SET_ATTITUDE_TARGET: THROTTLE_IGNORE refused; an attitude (ATTITUDE_IGNORE
  clear) must be a unit quaternion (+-1e-3) and is flown with the rates as
  feed-forward only; the body rates are flown with ATTITUDE_IGNORE set, all
  three or none (a partial rate mask is refused; none: zero rates). The
  ``thrust`` field is read as a **climb rate** (0.5 holds, 1 climbs at
  WPNAV_SPEED_UP, 0 descends at WPNAV_SPEED_DN) unless GUID_OPTIONS bit 3 is
  set; then it is thrust, clamped to -1..1, and at or below 0 the motors idle
  (a fast descent). Non-finite fields are refused (no proof of life);
- GUID_TIMEOUT (s) without a setpoint: the vehicle **stays in GUIDED**, levels
  at its yaw and holds its altitude (climb rate 0), as ArduCopter does; it
  does not hold its horizontal position;
- parameters GUID_OPTIONS (INT32), GUID_TIMEOUT, MOT_THST_HOVER, WPNAV_SPEED_UP,
  WPNAV_SPEED_DN (cm/s), LAND_SPEED (cm/s), SYSID_THISMAV; INT32 values are
  sent as plain numbers in the float field (ArduPilot's encoding, not PX4's bytewise one);
- REQUEST_DATA_STREAM for the streams it can produce (:meth:`ArduCopterSimDialect.data_streams`).

One instance per vehicle: it reads the live GUID_OPTIONS and WPNAV speeds from
the parameter table it created (:meth:`ArduCopterSimDialect.parameters`),
which PARAM_SET changes.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Optional

import numpy as np

from gameflight import frames
from gameflight.config.vehicle_sim import VehicleSimOptions
from gameflight.errors import InputError
from gameflight.link import ardupilot, px4
from gameflight.link.ardupilot import ArduMode, CopterMode
from gameflight.vehicle_sim.dialect import Role, Setpoint, SimDialect, SimParam
from gameflight.vehicle_sim.px4 import PX4

__all__ = ["ArduCopterSimDialect", "SIM_AUTOPILOTS", "sim_dialect"]


class ArduCopterSimDialect:
    """ArduCopter behind :class:`gameflight.vehicle_sim.dialect.SimDialect` (see the module docstring).

    Parameters
    ----------
    guid_options : int
        GUID_OPTIONS at boot (ArduPilot's default 0: thrust read as a climb rate; 8: as thrust).
    guid_timeout_s : float
        GUID_TIMEOUT at boot (s, ArduPilot's default 3).
    """

    name = "ArduPilot"
    autopilot = px4.MAV_AUTOPILOT_ARDUPILOTMEGA
    mav_type = px4.MAV_TYPE_QUADROTOR
    boot_role = Role.HOLD
    stream_loss_role = Role.EXTERNAL  # stays in GUIDED: see timed_out_setpoint
    external_needs_stream = False
    arm_in_external_needs_stream = False
    stream_loss_timeout_param = "GUID_TIMEOUT"
    hover_thrust_param = "MOT_THST_HOVER"

    _ROLES = {
        CopterMode.GUIDED: Role.EXTERNAL,
        CopterMode.LOITER: Role.HOLD,
        CopterMode.BRAKE: Role.HOLD,
        CopterMode.LAND: Role.LAND,
    }
    _BY_ROLE = {Role.EXTERNAL: ardupilot.GUIDED, Role.HOLD: ardupilot.LOITER, Role.LAND: ardupilot.LAND}

    def __init__(self, guid_options: int = 0, guid_timeout_s: float = ardupilot.GUID_TIMEOUT_DEFAULT_S):
        self.guid_options = int(guid_options)
        self.guid_timeout_s = float(guid_timeout_s)
        self._params: dict[str, SimParam] | None = None

    # ------------------------------------------------------------------ modes
    def mode_for(self, role: Role) -> ArduMode:
        return self._BY_ROLE[role]

    def role_of(self, mode: ArduMode) -> Role:
        return self._ROLES.get(mode.number, Role.OTHER)

    def mode_name(self, mode: ArduMode) -> str:
        return mode.name

    def heartbeat_custom_mode(self, mode: ArduMode) -> int:
        return mode.custom_mode

    def mode_from_command(self, param2: float, param3: float) -> ArduMode:
        """DO_SET_MODE: param2 = the mode number (param3 unused)."""
        return ArduMode(int(round(param2)))

    def mode_from_custom_mode(self, custom_mode: int) -> ArduMode:
        return ArduMode(int(custom_mode))

    # ------------------------------------------------------------------ parameters
    def parameters(self, options: VehicleSimOptions, hover_throttle: float) -> dict[str, SimParam]:
        self._params = {
            "GUID_OPTIONS": SimParam(self.guid_options, is_int=True),
            "GUID_TIMEOUT": SimParam(self.guid_timeout_s),
            "MOT_THST_HOVER": SimParam(options.reported_hover_throttle or hover_throttle),
            "WPNAV_SPEED_UP": SimParam(250.0),  # cm/s
            "WPNAV_SPEED_DN": SimParam(150.0),  # cm/s
            "LAND_SPEED": SimParam(100.0 * options.land_speed_m_s),  # cm/s
            "SYSID_THISMAV": SimParam(options.system_id, is_int=True),
        }
        return self._params

    def _param(self, name: str, default: float) -> float:
        return float(self._params[name].value) if self._params is not None else float(default)

    @property
    def thrust_as_thrust(self) -> bool:
        """GUID_OPTIONS bit 3 is set now."""
        opts = int(self._param("GUID_OPTIONS", self.guid_options))
        return bool(opts & ardupilot.GUID_OPTIONS_THRUST_AS_THRUST)

    def param_type(self, param: SimParam) -> int:
        return px4.MAV_PARAM_TYPE_INT32 if param.is_int else px4.MAV_PARAM_TYPE_REAL32

    def param_wire_value(self, param: SimParam) -> float:
        """ArduPilot sends every parameter as a plain number in the float field (INT32 cast, not bytewise)."""
        return float(param.value)

    # ------------------------------------------------------------------ setpoints
    def climb_rate_of(self, thrust: float) -> float:
        """ArduCopter's climb-rate reading of ``thrust`` (m/s, up): 0.5 holds, 1 WPNAV_SPEED_UP, 0 -WPNAV_SPEED_DN."""
        t = min(max(float(thrust), 0.0), 1.0)
        if t == 0.5:
            return 0.0
        if t > 0.5:
            return (t - 0.5) * 2.0 * self._param("WPNAV_SPEED_UP", 250.0) / 100.0
        return (0.5 - t) * 2.0 * -self._param("WPNAV_SPEED_DN", 150.0) / 100.0

    def read_attitude_target(self, msg: Any, now: float) -> Optional[Setpoint]:
        """SET_ATTITUDE_TARGET as ArduCopter's GUIDED handler reads it (see the module docstring); None: refused."""
        mask = int(msg.type_mask)
        values = [float(c) for c in msg.q] + [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust]
        if not all(math.isfinite(v) for v in values):
            return None
        if mask & px4.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
            return None  # ArduCopter re-initialises GUIDED
        rate_bits = [
            bool(mask & b)
            for b in (
                px4.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
                px4.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
                px4.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
            )
        ]
        if any(rate_bits) and not all(rate_bits):
            return None  # the body rates are ill-defined: all three or none
        q_enu_flu = None
        omega_flu = None
        if not mask & px4.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            q = np.array([float(c) for c in msg.q])
            if abs(float(np.linalg.norm(q)) - 1.0) > 1e-3:
                return None  # "the attitude quaternion is ill-defined"
            q_enu_flu = frames.q_ned_frd_to_enu_flu(q)  # the rates are feed-forward only on this path
        elif not any(rate_bits):
            omega_flu = frames.frd_to_flu([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate])
        else:
            omega_flu = np.zeros(3)  # attitude and rates ignored: a zero-rate command
        if self.thrust_as_thrust:
            thrust_norm = max(min(float(msg.thrust), 1.0), -1.0)
            climb = None
            thrust_norm = max(thrust_norm, 0.0)  # at or below 0: motors at idle, a fast descent
        else:
            thrust_norm = min(max(float(msg.thrust), 0.0), 1.0)
            climb = self.climb_rate_of(thrust_norm)
        return Setpoint(
            t=now,
            thrust_norm=thrust_norm,
            omega_flu=omega_flu,
            yaw_rate_ignored=False,
            q_enu_flu=q_enu_flu,
            type_mask=mask,
            climb_rate_m_s=climb,
        )

    def data_streams(self) -> dict[int, tuple[int, ...]]:
        """ArduCopter's MAV_DATA_STREAM groups, restricted to the messages this simulator produces:
        EXTENDED_STATUS (2) SYS_STATUS and EXTENDED_SYS_STATE, POSITION (6) LOCAL_POSITION_NED, EXTRA1 (10) ATTITUDE."""
        return {
            2: (px4.MSG_ID_SYS_STATUS, px4.MSG_ID_EXTENDED_SYS_STATE),
            6: (px4.MSG_ID_LOCAL_POSITION_NED,),
            10: (px4.MSG_ID_ATTITUDE,),
        }

    def timed_out_setpoint(self, last: Setpoint) -> Setpoint:
        """GUID_TIMEOUT passed: level at the current yaw, zero rates, climb rate 0 (``angle_control_run``)."""
        return replace(last, omega_flu=np.zeros(3), q_enu_flu=None, climb_rate_m_s=0.0, level_hold=True)

    def autopilot_version(self) -> tuple[int, bytes, int]:
        version = (4 << 24) | (5 << 16) | (7 << 8) | 255  # reported as ArduCopter 4.5.7, official
        return version, b"gameflt\0", 0x6761_6D65_6172_6475

    def __repr__(self) -> str:
        return f"ArduCopterSimDialect(guid_options={self.guid_options}, guid_timeout_s={self.guid_timeout_s:g})"


#: ``gameflight sitl --mavlink URL --autopilot NAME``: the simulated autopilots by name
SIM_AUTOPILOTS = ("px4", "ardupilot")


def sim_dialect(name: str, **kwargs) -> SimDialect:
    """The simulated dialect called ``name`` (:data:`SIM_AUTOPILOTS`); ArduCopter's takes ``guid_options``,
    ``guid_timeout_s``. :class:`InputError` for another name."""
    if name == "px4":
        return PX4
    if name == "ardupilot":
        return ArduCopterSimDialect(**kwargs)
    raise InputError(f"--autopilot must be one of {', '.join(SIM_AUTOPILOTS)}, not {name!r}")
