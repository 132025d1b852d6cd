"""ArduCopter conventions on MAVLink: its custom modes, the GUIDED rules gameflight relies on, its parameters.

Plain Python (no pymavlink), shared by the flyer and the simulated ArduCopter.
What follows was read in ArduPilot's source (``ArduCopter/mode.h``,
``ArduCopter/GCS_Mavlink.cpp::handle_message_set_attitude_target``,
``ArduCopter/mode_guided.cpp``, ``ArduCopter/Parameters.cpp``) and is
summarised in docs/ardupilot.md:

- HEARTBEAT ``autopilot`` = MAV_AUTOPILOT_ARDUPILOTMEGA (3); ``custom_mode`` is
  the plain mode number (GUIDED 4, LOITER 5, LAND 9, BRAKE 17, ...);
  MAV_CMD_DO_SET_MODE takes param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and
  param2 = the mode number;
- SET_ATTITUDE_TARGET acts only in GUIDED; body rates are used only with
  ATTITUDE_IGNORE set and all three rates given (4.1 and later);
  THROTTLE_IGNORE is refused; the ``thrust`` field is a *climb rate*
  (0.5 holds, 1 climbs at WPNAV_SPEED_UP, 0 descends at WPNAV_SPEED_DN) unless
  GUID_OPTIONS bit 3 (value 8, "SetAttitudeTarget interprets Thrust As
  Thrust") is set; then it is thrust clamped to -1..1, and a thrust at or
  below 0 is the motors at idle (a fast descent, and on the ground no take-off);
- GUID_TIMEOUT (s, default 3, range 0.1..5): with no SET_ATTITUDE_TARGET for
  that long the vehicle *stays in GUIDED*, levels (keeping its yaw target),
  zeroes the rates and holds its altitude (climb rate 0); it does not
  hold its horizontal position;
- MOT_THST_HOVER (0.125..0.6875, default 0.35): the learned hover throttle.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from gameflight.link.dialect import CommandSpec, CommonArming, ParamRange, ParamRequirement
from gameflight.link.px4 import (
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_CMD_DO_SET_MODE,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_PARAM_TYPE_INT32,
)

__all__ = [
    "ArduPilotDialect",
    "CopterMode",
    "ArduMode",
    "GUIDED",
    "LOITER",
    "BRAKE",
    "LAND",
    "GUID_OPTIONS_THRUST_AS_THRUST",
    "GUID_TIMEOUT_DEFAULT_S",
    "GUID_TIMEOUT_RANGE_S",
    "MOT_THST_HOVER_DEFAULT",
    "MOT_THST_HOVER_RANGE",
    "THRUST_FLOOR_NORM",
]


class CopterMode(IntEnum):
    """ArduCopter flight modes (``ArduCopter/mode.h``, ``enum class Number``): the HEARTBEAT custom_mode."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    DRIFT = 11
    SPORT = 13
    FLIP = 14
    AUTOTUNE = 15
    POSHOLD = 16
    BRAKE = 17
    THROW = 18
    AVOID_ADSB = 19
    GUIDED_NOGPS = 20
    SMART_RTL = 21
    FLOWHOLD = 22
    FOLLOW = 23
    ZIGZAG = 24
    SYSTEMID = 25
    AUTOROTATE = 26
    AUTO_RTL = 27
    TURTLE = 28


#: GUID_OPTIONS bit 3 (value 8): "SetAttitudeTarget interprets Thrust As Thrust" (else a climb rate)
GUID_OPTIONS_THRUST_AS_THRUST = 8
#: GUID_TIMEOUT default and range (s)
GUID_TIMEOUT_DEFAULT_S = 3.0
GUID_TIMEOUT_RANGE_S = (0.1, 5.0)
#: MOT_THST_HOVER default and range (normalised throttle, ``AP_MotorsMulticopter.cpp``)
MOT_THST_HOVER_DEFAULT = 0.35
MOT_THST_HOVER_RANGE = (0.125, 0.6875)
#: the lowest thrust sent to ArduPilot: above 0, since 0 or less under GUID_OPTIONS bit 3 is idle (a fast descent)
THRUST_FLOOR_NORM = 0.01


@dataclass(frozen=True)
class ArduMode:
    """An ArduCopter mode: its number (the HEARTBEAT custom_mode)."""

    number: int

    @property
    def custom_mode(self) -> int:
        return int(self.number)

    @property
    def name(self) -> str:
        """The name Mission Planner and MAVProxy show (``GUIDED``, ``BRAKE``); ``MODE(n)`` for an unknown number."""
        try:
            return CopterMode(self.number).name
        except ValueError:
            return f"MODE({self.number})"

    def __str__(self) -> str:
        return self.name


GUIDED = ArduMode(CopterMode.GUIDED)
LOITER = ArduMode(CopterMode.LOITER)
BRAKE = ArduMode(CopterMode.BRAKE)
LAND = ArduMode(CopterMode.LAND)


class ArduPilotDialect(CommonArming):
    """ArduCopter behind :class:`gameflight.link.dialect.AutopilotDialect` (see the module docstring).

    - the flight is flown in GUIDED (4); the hand-over is BRAKE (17: stops and
      holds position, pilot sticks ignored, unlike LOITER which reads them),
      LAND (9) with ``--land``;
    - mode requests: MAV_CMD_DO_SET_MODE(CUSTOM_MODE_ENABLED [| SAFETY_ARMED], number);
      arming MAV_CMD_COMPONENT_ARM_DISARM(1), force-disarm (0, 21196);
    - MOT_THST_HOVER (0.125..0.6875) is the hover throttle for ``hover_throttle: auto``;
    - GUID_TIMEOUT (default 3 s) is how long GUIDED waits for a setpoint before levelling;
    - GUIDED needs no stream before the switch (it starts in position control);
    - before arming GUID_OPTIONS must have bit 3 set (else the thrust is read as a climb rate);
    - thrust is never sent below :data:`THRUST_FLOOR_NORM`;
    - pymavlink backend only (``fly`` checks and sets GUID_OPTIONS with PARAM_SET; see docs/ardupilot.md for MAVSDK).
    """

    name = "ArduPilot"
    autopilot_type = MAV_AUTOPILOT_ARDUPILOTMEGA
    offboard_mode = GUIDED
    hold_mode = BRAKE
    land_mode = LAND
    hover_param = ParamRange("MOT_THST_HOVER", *MOT_THST_HOVER_RANGE, unit="norm")
    offboard_loss_param = "GUID_TIMEOUT"
    offboard_loss_default_s = GUID_TIMEOUT_DEFAULT_S
    stream_before_switch = False
    min_stream_rate_hz = 1.0 / GUID_TIMEOUT_DEFAULT_S
    required_params = (
        ParamRequirement(
            "GUID_OPTIONS",
            GUID_OPTIONS_THRUST_AS_THRUST,
            "bit 3 (value 8, SetAttitudeTarget interprets thrust as thrust) is clear, "
            "so ArduCopter would read the thrust sent as a climb rate",
            MAV_PARAM_TYPE_INT32,
        ),
    )
    thrust_floor_norm = THRUST_FLOOR_NORM
    backends = ("pymavlink",)
    #: how long GUIDED waits for a setpoint before it levels (docs/ardupilot.md, failsafe table): read and reported
    reported_params = ("GUID_TIMEOUT",)

    def decode_mode(self, custom_mode: int) -> ArduMode:
        return ArduMode(int(custom_mode))

    def in_offboard(self, custom_mode: int) -> bool:
        return int(custom_mode) == CopterMode.GUIDED

    def is_armed(self, base_mode: int) -> bool:
        return bool(int(base_mode) & MAV_MODE_FLAG_SAFETY_ARMED)

    def mode_request(self, mode: ArduMode, armed: bool) -> CommandSpec:
        base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        return CommandSpec(MAV_CMD_DO_SET_MODE, (float(base), float(mode.number), 0.0), f"DO_SET_MODE {mode.name}")

    def __repr__(self) -> str:
        return "ArduPilotDialect()"
