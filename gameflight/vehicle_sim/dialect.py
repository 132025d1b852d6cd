"""What differs between simulated autopilots: the :class:`SimDialect` protocol and the types it speaks.

The protocol state machine (:mod:`gameflight.vehicle_sim.protocol`) knows
three things a companion computer asks of an autopilot, as *roles*: fly my
setpoints (:attr:`Role.EXTERNAL`: PX4's OFFBOARD, ArduCopter's GUIDED), hold
position (:attr:`Role.HOLD`: PX4's AUTO.LOITER, ArduCopter's LOITER/BRAKE) and
land (:attr:`Role.LAND`). A dialect maps roles to its own modes and their
wire encoding (HEARTBEAT ``custom_mode``, DO_SET_MODE params, SET_MODE),
names its parameters, says what entering and keeping external control needs,
and reads SET_ATTITUDE_TARGET as that autopilot does. PX4 is
:class:`gameflight.vehicle_sim.px4.Px4SimDialect`; a simulated ArduCopter
is one more module implementing this protocol.
"""

from __future__ import annotations

import struct
from collections.abc import Hashable
from dataclasses import dataclass
from enum import Enum
from typing import Any, Optional, Protocol

import numpy as np

from gameflight.config.vehicle_sim import VehicleSimOptions

__all__ = ["Role", "SimParam", "Setpoint", "SimDialect"]


class Role(Enum):
    """What a flight mode does, as the simulated vehicle's controllers see it."""

    EXTERNAL = "external"  #: the companion's setpoints fly the vehicle (PX4 OFFBOARD, ArduCopter GUIDED)
    HOLD = "hold"  #: hold position and yaw where the mode was entered
    LAND = "land"  #: descend at the land speed, then auto-disarm
    OTHER = "other"  #: a mode this simulator does not fly (refused when asked for)


@dataclass
class SimParam:
    """One autopilot parameter: its value and whether it is an INT32 (else REAL32)."""

    value: float
    is_int: bool = False

    def float_bits_of_int(self) -> float:
        """The INT32 value's bytes read as a float32 (PX4's bytewise encoding in PARAM_VALUE.param_value)."""
        return struct.unpack("<f", struct.pack("<i", int(self.value)))[0]


@dataclass(frozen=True)
class Setpoint:
    """The last accepted SET_ATTITUDE_TARGET, converted to the paper's frames."""

    t: float  #: arrival, s since boot
    thrust_norm: float  #: 0..1, as sent (THROTTLE_IGNORE gives 0)
    omega_flu: Optional[np.ndarray]  #: body rates (rad/s, FLU) when the rate path is used
    yaw_rate_ignored: bool  #: keep the current yaw rate (PX4: yaw rate NaN)
    q_enu_flu: Optional[np.ndarray]  #: attitude (w, x, y, z, ENU/FLU) when the attitude path is used
    type_mask: int  #: as sent
    climb_rate_m_s: Optional[float] = (
        None  #: ArduCopter without GUID_OPTIONS bit 3: thrust read as a climb rate (m/s, up)
    )
    level_hold: bool = False  #: the stream timed out and the autopilot stays in its mode: level, hold yaw and altitude


class SimDialect(Protocol):
    """What a simulated autopilot says and accepts that another would say or accept differently.

    Modes are opaque hashable values of the dialect (PX4: ``Px4Mode``);
    the state machine only compares them and asks for their role and name.
    """

    #: readable autopilot name ("PX4"), for the CLI's banner
    name: str
    #: HEARTBEAT.autopilot (MAV_AUTOPILOT_*) and HEARTBEAT.type (MAV_TYPE_*)
    autopilot: int
    mav_type: int
    #: the role the vehicle boots in, and the one it falls back to when the setpoint stream is lost
    #: (EXTERNAL: it stays in its mode and flies :meth:`timed_out_setpoint` instead, as ArduCopter's GUIDED does)
    boot_role: Role
    stream_loss_role: Role
    #: entering EXTERNAL needs a live setpoint stream (else TEMPORARILY_REJECTED); PX4: yes, ArduCopter GUIDED: no
    external_needs_stream: bool
    #: arming while in EXTERNAL needs a live stream (else DENIED, unless forced)
    arm_in_external_needs_stream: bool
    #: the parameter holding the stream-loss timeout (s) and the one reporting the hover thrust (0..1)
    stream_loss_timeout_param: str
    hover_thrust_param: str

    def mode_for(self, role: Role) -> Hashable:
        """The dialect's mode that plays ``role`` (EXTERNAL, HOLD or LAND)."""

    def role_of(self, mode: Hashable) -> Role:
        """The role of one of the dialect's modes (OTHER when this simulator does not fly it)."""

    def mode_name(self, mode: Hashable) -> str:
        """Readable name, as the autopilot's ground station shows it ("OFFBOARD", "AUTO.LOITER")."""

    def heartbeat_custom_mode(self, mode: Hashable) -> int:
        """HEARTBEAT.custom_mode of a mode."""

    def mode_from_command(self, param2: float, param3: float) -> Hashable:
        """The mode a MAV_CMD_DO_SET_MODE asks for (params 2 and 3, finite; param1 was checked for
        CUSTOM_MODE_ENABLED)."""

    def mode_from_custom_mode(self, custom_mode: int) -> Hashable:
        """The mode a SET_MODE message's custom_mode asks for."""

    def parameters(self, options: VehicleSimOptions, hover_throttle: float) -> dict[str, SimParam]:
        """The parameters the vehicle answers PARAM_REQUEST_* for, in index order."""

    def param_type(self, param: SimParam) -> int:
        """PARAM_VALUE.param_type (MAV_PARAM_TYPE_*) of a parameter."""

    def param_wire_value(self, param: SimParam) -> float:
        """PARAM_VALUE.param_value of a parameter (the dialect's INT32 encoding)."""

    def read_attitude_target(self, msg: Any, now: float) -> Optional[Setpoint]:
        """A SET_ATTITUDE_TARGET (already addressed to this vehicle) as this autopilot reads it; None: rejected."""

    def data_streams(self) -> dict[int, tuple[int, ...]]:
        """REQUEST_DATA_STREAM's stream ids (MAV_DATA_STREAM) and the message ids each starts; {} = not supported."""

    def timed_out_setpoint(self, last: Setpoint) -> Setpoint:
        """What the vehicle flies when the stream is lost and ``stream_loss_role`` is EXTERNAL (PX4: never asked)."""

    def autopilot_version(self) -> tuple[int, bytes, int]:
        """(flight_sw_version, 8-byte custom version, uid) of AUTOPILOT_VERSION."""
