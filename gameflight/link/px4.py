"""PX4 conventions on MAVLink: custom modes, the MAV_* numbers gameflight uses, offboard timing.

Plain Python (no pymavlink), so both the flyer and the simulated vehicle can
import it cheaply; ``tests/test_vehicle_sim_protocol.py`` checks every number
here against pymavlink's generated definitions.

PX4 custom mode (``px4_custom_mode.h``): the HEARTBEAT's 32-bit
``custom_mode`` is the union ``{uint16 reserved; uint8 main_mode; uint8
sub_mode}``, little-endian, so::

    custom_mode = main << 16 | sub << 24

OFFBOARD is 0x00060000, Hold (AUTO.LOITER) 0x03040000, Land (AUTO.LAND)
0x06040000. ``MAV_CMD_DO_SET_MODE`` takes the same pair as param2 (main) and
param3 (sub), with param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from gameflight.link.dialect import (  # the two arming numbers are MAVLink common's, kept here as PX4 uses them
    ARM_DISARM_FORCE_MAGIC,  # noqa: F401
    MAV_CMD_COMPONENT_ARM_DISARM,  # noqa: F401
    CommandResult,
    CommandSpec,
    CommonArming,
    ParamRange,
    command_result_name,
)

# --- HEARTBEAT ---------------------------------------------------------------
MAV_TYPE_QUADROTOR = 2
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_UNINIT = 0
MAV_STATE_BOOT = 1
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5
MAV_STATE_EMERGENCY = 6

# --- components ----------------------------------------------------------------
MAV_COMP_ID_ALL = 0
MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_ONBOARD_COMPUTER = 191
MAV_COMP_ID_MISSIONPLANNER = 190
#: system id PX4 uses by default (MAV_SYS_ID)
PX4_SYSTEM_ID = 1

# --- commands (COMMAND_LONG.command) --------------------------------------------
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_GET_HOME_POSITION = 410
MAV_CMD_REQUEST_PROTOCOL_VERSION = 519
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520

# --- COMMAND_ACK.result -----------------------------------------------------------
# (MAVLink common numbers, defined once in gameflight.link.dialect.CommandResult)
MAV_RESULT_ACCEPTED = CommandResult.ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = CommandResult.TEMPORARILY_REJECTED
MAV_RESULT_DENIED = CommandResult.DENIED
MAV_RESULT_UNSUPPORTED = CommandResult.UNSUPPORTED
MAV_RESULT_FAILED = CommandResult.FAILED
MAV_RESULT_IN_PROGRESS = CommandResult.IN_PROGRESS

MAV_RESULT_NAMES = {
    MAV_RESULT_ACCEPTED: "ACCEPTED",
    MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
    MAV_RESULT_DENIED: "DENIED",
    MAV_RESULT_UNSUPPORTED: "UNSUPPORTED",
    MAV_RESULT_FAILED: "FAILED",
    MAV_RESULT_IN_PROGRESS: "IN_PROGRESS",
}

# --- message ids ---------------------------------------------------------------------
MSG_ID_HEARTBEAT = 0
MSG_ID_SYS_STATUS = 1
MSG_ID_PING = 4
MSG_ID_SET_MODE = 11
MSG_ID_PARAM_VALUE = 22
MSG_ID_ATTITUDE = 30
MSG_ID_ATTITUDE_QUATERNION = 31
MSG_ID_LOCAL_POSITION_NED = 32
MSG_ID_ATTITUDE_TARGET = 83
MSG_ID_AUTOPILOT_VERSION = 148
MSG_ID_HOME_POSITION = 242
MSG_ID_EXTENDED_SYS_STATE = 245
MSG_ID_ODOMETRY = 331

# --- SET_ATTITUDE_TARGET.type_mask (ATTITUDE_TARGET_TYPEMASK: a set bit means "ignore") ---
ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE = 1
ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE = 2
ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE = 4
ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET = 32
ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE = 64
ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE = 128
#: body rates (FRD, rad/s) + collective thrust (0..1), attitude ignored: what gameflight and MAVSDK send
TYPE_MASK_BODY_RATES_THRUST = ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE

# --- frames, estimators, landed state --------------------------------------------------
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
MAV_FRAME_LOCAL_FRD = 20
MAV_ESTIMATOR_TYPE_UNKNOWN = 0
MAV_ESTIMATOR_TYPE_VISION = 2
MAV_ESTIMATOR_TYPE_VIO = 3
MAV_ESTIMATOR_TYPE_MOCAP = 6
MAV_ESTIMATOR_TYPE_AUTOPILOT = 8
MAV_LANDED_STATE_UNDEFINED = 0
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_TAKEOFF = 3
MAV_LANDED_STATE_LANDING = 4
MAV_VTOL_STATE_UNDEFINED = 0

# --- PARAM_VALUE.param_type ---------------------------------------------------------------
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9

# --- AUTOPILOT_VERSION.capabilities (MAV_PROTOCOL_CAPABILITY) ----------------------------
MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT = 2
MAV_PROTOCOL_CAPABILITY_COMMAND_INT = 8
MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET = 128
MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED = 256
MAV_PROTOCOL_CAPABILITY_MAVLINK2 = 8192

# --- offboard timing (PX4 commander) ---------------------------------------------------------
#: COM_OF_LOSS_T default (s): offboard is lost after this long without a setpoint
COM_OF_LOSS_T_DEFAULT_S = 1.0
#: the setpoint stream must be at least this fast before and during offboard (Hz)
OFFBOARD_MIN_RATE_HZ = 2.0
#: MPC_THR_HOVER default (normalised thrust)
MPC_THR_HOVER_DEFAULT = 0.5
#: MPC_THR_HOVER's range in PX4's parameter definition (normalised thrust)
MPC_THR_HOVER_RANGE = (0.1, 0.8)


class MainMode(IntEnum):
    """PX4 main modes (``PX4_CUSTOM_MAIN_MODE_*``)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class AutoSubMode(IntEnum):
    """PX4 AUTO sub modes (``PX4_CUSTOM_SUB_MODE_AUTO_*``)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    RTGS = 7
    FOLLOW_TARGET = 8


def encode_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT custom_mode of a PX4 (main, sub) pair: ``main << 16 | sub << 24``."""
    if not (0 <= int(main) <= 255 and 0 <= int(sub) <= 255):
        raise ValueError(f"PX4 main and sub modes are bytes, got main={main}, sub={sub}")
    return (int(main) << 16) | (int(sub) << 24)


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 HEARTBEAT custom_mode (the reserved low 16 bits are ignored)."""
    custom_mode = int(custom_mode)
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


@dataclass(frozen=True)
class Px4Mode:
    """A PX4 flight mode as a (main, sub) pair."""

    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        """The HEARTBEAT custom_mode (``main << 16 | sub << 24``)."""
        return encode_custom_mode(self.main, self.sub)

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> Px4Mode:
        main, sub = decode_custom_mode(custom_mode)
        return cls(main, sub)

    @property
    def name(self) -> str:
        """Readable name as PX4 and QGroundControl show it: ``OFFBOARD``, ``AUTO.LOITER`` ..."""
        try:
            main = MainMode(self.main).name
        except ValueError:
            return f"MODE({self.main},{self.sub})"
        if self.main == MainMode.AUTO:
            try:
                return f"AUTO.{AutoSubMode(self.sub).name}"
            except ValueError:
                return f"AUTO.{self.sub}"
        return main

    def __str__(self) -> str:
        return self.name


OFFBOARD = Px4Mode(MainMode.OFFBOARD, 0)
HOLD = Px4Mode(MainMode.AUTO, AutoSubMode.LOITER)  #: "Hold" in QGroundControl
LAND = Px4Mode(MainMode.AUTO, AutoSubMode.LAND)
TAKEOFF = Px4Mode(MainMode.AUTO, AutoSubMode.TAKEOFF)
POSCTL = Px4Mode(MainMode.POSCTL, 0)
MANUAL = Px4Mode(MainMode.MANUAL, 0)


def is_offboard(custom_mode: int) -> bool:
    """True when a PX4 HEARTBEAT custom_mode says OFFBOARD."""
    return decode_custom_mode(custom_mode)[0] == MainMode.OFFBOARD


def is_armed(base_mode: int) -> bool:
    """True when a HEARTBEAT base_mode has MAV_MODE_FLAG_SAFETY_ARMED."""
    return bool(int(base_mode) & MAV_MODE_FLAG_SAFETY_ARMED)


def result_name(result: int) -> str:
    """MAV_RESULT name of a COMMAND_ACK result."""
    return command_result_name(result)


class Px4Dialect(CommonArming):
    """PX4 behind :class:`gameflight.link.dialect.AutopilotDialect` (``px4_custom_mode.h``, ``commander``).

    - modes: :class:`Px4Mode`, ``custom_mode = main << 16 | sub << 24``; the
      flight is flown in OFFBOARD (main mode 6, any sub mode counts as in it);
      Hold is AUTO.LOITER, Land AUTO.LAND;
    - mode requests: MAV_CMD_DO_SET_MODE(CUSTOM_MODE_ENABLED [| SAFETY_ARMED
      when armed], main, sub); arming MAV_CMD_COMPONENT_ARM_DISARM(1);
      force-disarm MAV_CMD_COMPONENT_ARM_DISARM(0, 21196);
    - MPC_THR_HOVER (0.1..0.8) is the hover thrust; PX4 does not scale the
      offboard thrust by it, the companion does;
    - COM_OF_LOSS_T (default 1 s): offboard is left after this long without a
      setpoint; the stream (>= 2 Hz) must run before OFFBOARD is asked;
    - target: the heartbeat's own (system, component).
    """

    name = "PX4"
    autopilot_type = MAV_AUTOPILOT_PX4
    offboard_mode = OFFBOARD
    hold_mode = HOLD
    land_mode = LAND
    hover_param = ParamRange("MPC_THR_HOVER", *MPC_THR_HOVER_RANGE, unit="norm")
    offboard_loss_param = "COM_OF_LOSS_T"
    offboard_loss_default_s = COM_OF_LOSS_T_DEFAULT_S
    stream_before_switch = True
    min_stream_rate_hz = OFFBOARD_MIN_RATE_HZ
    required_params = ()  # nothing to check before arming
    thrust_floor_norm = 0.0  # the shaper's min_throttle is the only floor
    backends = ("pymavlink", "mavsdk")
    reported_params = ()

    def decode_mode(self, custom_mode: int) -> Px4Mode:
        return Px4Mode.from_custom_mode(custom_mode)

    def in_offboard(self, custom_mode: int) -> bool:
        return is_offboard(custom_mode)

    def is_armed(self, base_mode: int) -> bool:
        return is_armed(base_mode)

    def mode_request(self, mode: Px4Mode, armed: bool) -> CommandSpec:
        base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        return CommandSpec(
            MAV_CMD_DO_SET_MODE, (float(base), float(mode.main), float(mode.sub)), f"DO_SET_MODE {mode.name}"
        )

    def __repr__(self) -> str:
        return "Px4Dialect()"
