"""Autopilot dialects: what differs between autopilots on the same MAVLink wire.

The flight session speaks to "an autopilot" through one :class:`AutopilotDialect`;
the dialect holds every autopilot-specific number and rule:

- modes: the HEARTBEAT's ``custom_mode`` decoded into a mode object with a
  ``name`` (and encoded back), the mode to fly in (PX4: OFFBOARD) and what
  being in it means, the hand-over modes at the end (Hold, Land);
- requests: the COMMAND_LONG (command + params) that asks for a mode, arms,
  or force-disarms (:class:`CommandSpec`);
- parameters: the hover-thrust parameter and its valid range
  (:class:`ParamRange`; PX4: MPC_THR_HOVER), the offboard-loss timeout
  parameter (PX4: COM_OF_LOSS_T);
- target ids: the (system, component) to address, from the heartbeat;
- offboard semantics: whether the setpoint stream must run before the
  switch, and its minimum rate;
- pre-flight: parameters whose bits must be set before arming
  (:class:`ParamRequirement`; ArduPilot: GUID_OPTIONS bit 3), the lowest
  thrust ever sent (``thrust_floor_norm``; ArduPilot: above 0) and the
  ``fly`` backends that can fly it.

:func:`gameflight.link.dialects.dialect_for` chooses the dialect from the
heartbeat's ``autopilot`` field (MAV_AUTOPILOT); an autopilot with no dialect
is refused (exit 2) before anything is commanded. Adding an autopilot (issue
13: ArduPilot) is a new module implementing :class:`AutopilotDialect` (as
:mod:`gameflight.link.px4` does with ``Px4Dialect``) plus one line in
``gameflight.link.dialects.DIALECTS``; the session does not change.

Plain Python (no pymavlink): numbers only.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol, runtime_checkable

__all__ = [
    "AutopilotDialect",
    "AutopilotMode",
    "CommandResult",
    "CommandSpec",
    "command_result_name",
    "ParamRange",
    "ParamRequirement",
]


class CommandResult(IntEnum):
    """COMMAND_ACK.result (MAV_RESULT, common.xml): the same numbers for every autopilot."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5


def command_result_name(result: int) -> str:
    """MAV_RESULT name of a COMMAND_ACK result (``ACCEPTED``; ``MAV_RESULT(9)`` for a number it does not know)."""
    try:
        return CommandResult(int(result)).name
    except ValueError:
        return f"MAV_RESULT({int(result)})"


@runtime_checkable
class AutopilotMode(Protocol):
    """A flight mode of one autopilot: its readable ``name`` and its HEARTBEAT ``custom_mode``."""

    @property
    def name(self) -> str: ...

    @property
    def custom_mode(self) -> int: ...


@dataclass(frozen=True)
class CommandSpec:
    """A COMMAND_LONG to send: ``command`` (MAV_CMD), ``params`` (param1.. in order, the rest 0) and a
    readable ``label`` for messages (``DO_SET_MODE OFFBOARD``)."""

    command: int
    params: tuple[float, ...]
    label: str


#: MAVLink common: MAV_CMD_COMPONENT_ARM_DISARM, and its param2 that forces arming past checks / disarming in flight
MAV_CMD_COMPONENT_ARM_DISARM = 400
ARM_DISARM_FORCE_MAGIC = 21196


class CommonArming:
    """What every dialect here shares from MAVLink common (a mixin): arming, forced disarming, target ids."""

    def arm_request(self) -> CommandSpec:
        return CommandSpec(MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), "arm")

    def force_disarm_request(self) -> CommandSpec:
        return CommandSpec(MAV_CMD_COMPONENT_ARM_DISARM, (0.0, float(ARM_DISARM_FORCE_MAGIC)), "force disarm")

    def disarm_request(self) -> CommandSpec:
        return CommandSpec(MAV_CMD_COMPONENT_ARM_DISARM, (0.0,), "disarm")

    def target_ids(self, system: int, component: int) -> tuple[int, int]:
        return int(system), int(component)


@dataclass(frozen=True)
class ParamRange:
    """An autopilot parameter and the range the autopilot itself allows (``low <= value <= high``, its unit)."""

    name: str
    low: float
    high: float
    unit: str = ""

    def contains(self, value: float) -> bool:
        return self.low <= float(value) <= self.high


@dataclass(frozen=True)
class ParamRequirement:
    """An integer bitmask parameter whose ``bits`` must all be set before arming (``value & bits == bits``).

    ``why`` says what is wrong when they are clear, for the refusal message;
    ``param_type`` is its MAV_PARAM_TYPE (6 = INT32).
    """

    name: str
    bits: int
    why: str
    param_type: int = 6

    def satisfied_by(self, value: float) -> bool:
        return (int(round(float(value))) & self.bits) == self.bits

    def fixed(self, value: float) -> int:
        """The value with the required bits set (the other bits kept)."""
        return int(round(float(value))) | self.bits


@runtime_checkable
class AutopilotDialect(Protocol):
    """What the ``fly`` session needs to know about the autopilot it flies (see the module docstring).

    Attributes
    ----------
    name : str
        The autopilot's name in messages (``PX4``).
    autopilot_type : int
        The HEARTBEAT ``autopilot`` value it answers to (MAV_AUTOPILOT).
    offboard_mode, hold_mode, land_mode : AutopilotMode
        The mode the flight is flown in; the hand-over after a failsafe or a
        completed flight (Hold); the hand-over with ``--land``.
    hover_param : ParamRange
        The hover-thrust parameter (normalised thrust) for ``hover_throttle: auto``.
    offboard_loss_param : str
        The parameter that says how long the autopilot waits without setpoints.
    offboard_loss_default_s : float
        Its default (s).
    stream_before_switch : bool
        The setpoint stream must already run when the offboard mode is asked.
    min_stream_rate_hz : float
        The slowest setpoint stream the autopilot accepts as alive (Hz).
    required_params : tuple of ParamRequirement
        Checked before arming (PX4: none; ArduPilot: GUID_OPTIONS bit 3).
    thrust_floor_norm : float
        No setpoint's thrust is sent below this (PX4: 0; ArduPilot: 0.01, never at or below 0).
    backends : tuple of str
        The ``fly --backend`` values that can fly this autopilot.
    reported_params : tuple of str
        Read before arming and reported (not changed): what decides the vehicle's own failsafe
        behaviour (ArduPilot: GUID_TIMEOUT; PX4: none, COM_OF_LOSS_T is set with ``fly.offboard_loss_s``).
    """

    name: str
    autopilot_type: int
    offboard_mode: AutopilotMode
    hold_mode: AutopilotMode
    land_mode: AutopilotMode
    hover_param: ParamRange
    offboard_loss_param: str
    offboard_loss_default_s: float
    stream_before_switch: bool
    min_stream_rate_hz: float
    required_params: tuple[ParamRequirement, ...]
    thrust_floor_norm: float
    backends: tuple[str, ...]
    reported_params: tuple[str, ...]

    def decode_mode(self, custom_mode: int) -> AutopilotMode:
        """The mode a HEARTBEAT ``custom_mode`` says."""

    def in_offboard(self, custom_mode: int) -> bool:
        """True when a HEARTBEAT ``custom_mode`` says the vehicle flies the offboard mode."""

    def is_armed(self, base_mode: int) -> bool:
        """True when a HEARTBEAT ``base_mode`` says armed."""

    def mode_request(self, mode: AutopilotMode, armed: bool) -> CommandSpec:
        """The command that asks for ``mode`` (``armed``: the vehicle is armed now)."""

    def arm_request(self) -> CommandSpec:
        """The command that arms."""

    def force_disarm_request(self) -> CommandSpec:
        """The command that disarms at once, in flight too (motors stop)."""

    def disarm_request(self) -> CommandSpec:
        """The command that disarms on the ground (not forced: an autopilot refuses it in the air)."""

    def target_ids(self, system: int, component: int) -> tuple[int, int]:
        """The (system, component) to address, given the autopilot heartbeat's source ids."""
