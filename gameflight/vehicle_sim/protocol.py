"""The simulated autopilot's protocol state machine: modes, arming, commands and ACKs, parameters, streams.

Pure: no sockets, no clock of its own. :meth:`VehicleProtocol.handle`
takes one received pymavlink message and the time ``now`` (s since boot)
and returns the replies; :meth:`VehicleProtocol.update` decides the
setpoint-stream watchdog and the auto-disarm after landing and returns the
telemetry that is due. What differs between autopilots (mode numbers, the
parameters, OFFBOARD/GUIDED rules, how SET_ATTITUDE_TARGET is read) comes
from a :class:`~gameflight.vehicle_sim.dialect.SimDialect`.

- a COMMAND_ACK for every COMMAND_LONG (and COMMAND_INT) addressed to it
  (UNSUPPORTED when unknown): arm/disarm (21196 forces), DO_SET_MODE into
  the EXTERNAL mode (PX4: only while a setpoint stream of at least 2 Hz is
  alive, otherwise TEMPORARILY_REJECTED), HOLD, LAND, NAV_LAND,
  SET_MESSAGE_INTERVAL (up to ``max_stream_rate_hz``, -1 off, 0 default),
  REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION;
- SET_ATTITUDE_TARGET read by the dialect; the EXTERNAL mode is lost after
  the dialect's stream-loss timeout (PX4: COM_OF_LOSS_T) without a setpoint;
- PARAM_REQUEST_READ / _LIST / PARAM_SET for the dialect's parameters, PING echo.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any, Optional

from gameflight.config.vehicle_sim import VehicleSimOptions
from gameflight.link import px4
from gameflight.vehicle_sim.dialect import Role, Setpoint, SimDialect, SimParam
from gameflight.vehicle_sim.telemetry import STREAMABLE

__all__ = ["SimStats", "VehicleProtocol", "param_id"]


def param_id(raw: Any) -> str:
    """A PARAM_* message's param_id as text (NUL-terminated, 16 chars at most)."""
    if isinstance(raw, (bytes, bytearray)):
        raw = raw.decode("ascii", errors="ignore")
    return str(raw).split("\x00", 1)[0].strip()


@dataclass
class SimStats:
    """Counters of the simulated vehicle."""

    received: int = 0
    sent: int = 0
    setpoints: int = 0  #: accepted SET_ATTITUDE_TARGET
    setpoints_rejected: int = 0  #: wrong target, non-finite values, or no usable path
    commands: int = 0
    by_result: dict[str, int] = field(default_factory=dict)


class VehicleProtocol:
    """The protocol state machine of one simulated autopilot.

    Parameters
    ----------
    dialect : :class:`SimDialect`
    options : :class:`VehicleSimOptions`
    mav : a pymavlink ``MAVLink`` object used only to encode replies (ACKs, PARAM_VALUE, PING)
    hover_throttle : the hover thrust (0..1) the hover parameter reports unless ``options`` says otherwise
    armed : armed at boot (a vehicle that starts in the air)
    landed : callable ``() -> bool``, whether the vehicle is on the ground now
    encode : callable ``(msg_id, now) -> message | None``, the telemetry encoder (streams, REQUEST_MESSAGE)
    on_event : callable ``(t, text)``, told of mode changes, arming, parameter changes
    on_hold : callable ``()``, called when HOLD or LAND is entered (the vehicle holds from where it is)
    """

    def __init__(
        self,
        dialect: SimDialect,
        options: VehicleSimOptions,
        mav: Any,
        *,
        hover_throttle: float,
        armed: bool,
        landed: Callable[[], bool],
        encode: Callable[[int, float], Any],
        on_event: Callable[[float, str], None],
        on_hold: Callable[[], None] = lambda: None,
    ):
        self.dialect = dialect
        self.options = options
        self.mav = mav
        self.armed = bool(armed)
        self.mode: Hashable = dialect.mode_for(dialect.boot_role)
        self._landed = landed
        self._encode = encode
        self._event = on_event
        self._on_hold = on_hold
        self.setpoint: Optional[Setpoint] = None  #: the last accepted SET_ATTITUDE_TARGET
        self._sp_times: deque[float] = deque(maxlen=2048)
        self._land_touchdown_t: Optional[float] = None
        self._external_since = 0.0  #: when the EXTERNAL mode was last entered (s)
        self.stats = SimStats()
        self.params: dict[str, SimParam] = dialect.parameters(options, hover_throttle)
        tel = 1.0 / options.telemetry_rate_hz
        st = 1.0 / options.status_rate_hz
        #: default interval (s) of each stream; None = off by default
        self.default_interval: dict[int, Optional[float]] = {
            px4.MSG_ID_HEARTBEAT: 1.0 / options.heartbeat_rate_hz,
            px4.MSG_ID_SYS_STATUS: st,
            px4.MSG_ID_ATTITUDE: tel,  # PX4 streams it too; MAVSDK's attitude_euler reads it
            px4.MSG_ID_ATTITUDE_QUATERNION: tel,
            px4.MSG_ID_LOCAL_POSITION_NED: tel,
            px4.MSG_ID_ATTITUDE_TARGET: None,
            px4.MSG_ID_HOME_POSITION: None,
            px4.MSG_ID_EXTENDED_SYS_STATE: st,
            px4.MSG_ID_ODOMETRY: tel,
        }
        self.interval: dict[int, Optional[float]] = dict(self.default_interval)
        self._next_due: dict[int, float] = {k: 0.0 for k in self.interval}

    # ------------------------------------------------------------------ state
    @property
    def role(self) -> Role:
        """The role of the current mode."""
        return self.dialect.role_of(self.mode)

    @property
    def mode_name(self) -> str:
        return self.dialect.mode_name(self.mode)

    @property
    def stream_loss_timeout_s(self) -> float:
        """The stream-loss timeout (s) as the dialect's parameter says now (PX4: COM_OF_LOSS_T)."""
        return float(self.params[self.dialect.stream_loss_timeout_param].value)

    def setpoint_stream_alive(self, now: float) -> bool:
        """True while setpoints arrive at least at ``offboard_min_rate_hz`` (the last is younger than one period)."""
        return self.setpoint is not None and (now - self.setpoint.t) <= 1.0 / self.options.offboard_min_rate_hz

    def setpoint_rate_hz(self, now: float) -> float:
        """Accepted setpoints per second over the last second."""
        return float(sum(1 for t in self._sp_times if now - t <= 1.0))

    def _set_mode(self, now: float, mode: Hashable, why: str = "") -> None:
        d = self.dialect
        if mode != self.mode:
            self._event(now, f"mode {d.mode_name(self.mode)} -> {d.mode_name(mode)}" + (f" ({why})" if why else ""))
        if mode != self.mode and d.role_of(mode) == Role.EXTERNAL:
            self._external_since = now
        self.mode = mode
        if d.role_of(mode) in (Role.HOLD, Role.LAND):
            self._on_hold()
            self._land_touchdown_t = None

    # ------------------------------------------------------------------ the clock
    def update(self, now: float) -> list:
        """Decide the time-driven transitions at ``now``; return the telemetry that is due."""
        self.mode_logic(now)
        return self._due_streams(now)

    def next_due(self, now: float) -> float:
        """The next time (s since boot) a stream is due (``inf`` when every stream is off)."""
        due = [self._next_due[mid] for mid, interval in self.interval.items() if interval is not None]
        return min(due) if due else math.inf

    def mode_logic(self, now: float) -> None:
        """The setpoint-stream watchdog (EXTERNAL lost after the timeout) and the auto-disarm after landing."""
        if self.role == Role.EXTERNAL:
            # the last setpoint (PX4 enters only with one); without any, the time of entry
            # (a dialect that needs no stream)
            last = self.setpoint.t if self.setpoint is not None else self._external_since
            timeout = self.stream_loss_timeout_s
            if now - last > timeout and self.dialect.stream_loss_role == Role.EXTERNAL:
                # the autopilot stays in its mode (ArduCopter GUIDED: level, hold yaw and altitude)
                if self.setpoint is not None and not self.setpoint.level_hold:
                    self.setpoint = self.dialect.timed_out_setpoint(self.setpoint)
                    self._on_hold()
                    self._event(now, f"{self.mode_name.lower()} timeout: no setpoint for {timeout:g} s, levelling")
            elif now - last > timeout:
                self._set_mode(
                    now,
                    self.dialect.mode_for(self.dialect.stream_loss_role),
                    f"{self.mode_name.lower()} lost: no setpoint for {timeout:g} s",
                )
        if self.role == Role.LAND and self.armed and self._landed():
            if self._land_touchdown_t is None:
                self._land_touchdown_t = now
            elif now - self._land_touchdown_t >= self.options.disarm_after_land_s:
                self.armed = False
                self._event(now, "disarmed after landing")

    def _due_streams(self, now: float) -> list:
        out = []
        for mid, interval in self.interval.items():
            if interval is None or now < self._next_due[mid]:
                continue
            msg = self._encode(mid, now)
            if msg is not None:
                out.append(msg)
            nxt = self._next_due[mid] + interval
            self._next_due[mid] = nxt if nxt > now else now + interval
        return out

    # ------------------------------------------------------------------ input
    def _for_me(self, target_system: int, target_component: int) -> bool:
        o = self.options
        return target_system in (0, o.system_id) and target_component in (0, o.component_id)

    def handle(self, msg, now: float) -> list:
        """Process one received message at ``now``; return the replies.

        The caller decides the time-driven transitions first
        (:meth:`mode_logic`), so a loss is decided before a late setpoint can refresh it.
        """
        self.stats.received += 1
        mtype = msg.get_type()
        if mtype == "SET_ATTITUDE_TARGET":
            self._handle_set_attitude_target(msg, now)
            return []
        if mtype == "COMMAND_LONG":
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
            return self._handle_command(int(msg.command), msg.target_system, msg.target_component, p, msg, now)
        if mtype == "COMMAND_INT":  # the same commands; x, y, z stand in for params 5..7
            p = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
            return self._handle_command(int(msg.command), msg.target_system, msg.target_component, p, msg, now)
        if mtype == "SET_MODE":
            if msg.target_system not in (0, self.options.system_id):
                return []
            result = self._request_mode(now, msg.base_mode, lambda: self.dialect.mode_from_custom_mode(msg.custom_mode))
            return [self._ack(px4.MAV_CMD_DO_SET_MODE, result, msg)]
        if mtype == "PARAM_REQUEST_READ":
            if not self._for_me(msg.target_system, msg.target_component):
                return []
            return self._param_read(param_id(msg.param_id), int(msg.param_index))
        if mtype == "PARAM_REQUEST_LIST":
            if not self._for_me(msg.target_system, msg.target_component):
                return []
            names = list(self.params)
            return [self._param_value(n, i) for i, n in enumerate(names)]
        if mtype == "PARAM_SET":
            if not self._for_me(msg.target_system, msg.target_component):
                return []
            name = param_id(msg.param_id)
            if name not in self.params or not math.isfinite(float(msg.param_value)):
                return []
            p = self.params[name]
            p.value = int(round(msg.param_value)) if p.is_int else float(msg.param_value)
            self._event(now, f"param {name} = {p.value:g}")
            return [self._param_value(name, list(self.params).index(name))]
        if mtype == "REQUEST_DATA_STREAM":  # ArduPilot's legacy stream request (no reply); PX4 ignores it
            if not self._for_me(msg.target_system, msg.target_component):
                return []
            self._request_data_stream(now, int(msg.req_stream_id), float(msg.req_message_rate), int(msg.start_stop))
            return []
        if mtype == "PING":
            if msg.target_system == 0 and msg.target_component == 0:
                return [self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())]
            return []
        return []

    def _handle_set_attitude_target(self, msg, now: float) -> None:
        """A SET_ATTITUDE_TARGET: target sys/comp must match or be 0, then the dialect reads it.

        An accepted one is proof of life; it drives the vehicle only in the
        EXTERNAL mode (and armed).
        """
        if not self._for_me(msg.target_system, msg.target_component):
            self.stats.setpoints_rejected += 1
            return
        sp = self.dialect.read_attitude_target(msg, now)
        if sp is None:
            self.stats.setpoints_rejected += 1
            return
        self.setpoint = sp
        self._sp_times.append(now)
        self.stats.setpoints += 1

    def _ack(self, command: int, result: int, msg):
        self.stats.commands += 1
        name = px4.result_name(result)
        self.stats.by_result[name] = self.stats.by_result.get(name, 0) + 1
        return self.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _handle_command(self, cmd: int, target_system: int, target_component: int, p: list, msg, now: float) -> list:
        """One COMMAND_LONG (or COMMAND_INT) addressed to this vehicle: act, and answer with one COMMAND_ACK."""
        o = self.options
        if cmd == px4.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            if target_system not in (0, o.system_id):
                return []
        elif not self._for_me(target_system, target_component):
            return []
        extra: list = []
        if cmd == px4.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm_disarm(now, p[0], p[1])
        elif cmd == px4.MAV_CMD_DO_SET_MODE:
            if math.isfinite(p[1]) and math.isfinite(p[2]):
                result = self._request_mode(now, p[0], lambda: self.dialect.mode_from_command(p[1], p[2]))
            else:
                result = px4.MAV_RESULT_DENIED
        elif cmd == px4.MAV_CMD_NAV_LAND:
            result = self._request_mode(
                now, px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, lambda: self.dialect.mode_for(Role.LAND)
            )
        elif cmd == px4.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(now, p[0], p[1])
        elif cmd == px4.MAV_CMD_REQUEST_MESSAGE:
            m = self._encode(int(round(p[0])), now) if math.isfinite(p[0]) else None
            if m is None:
                result = px4.MAV_RESULT_UNSUPPORTED
            else:
                result, extra = px4.MAV_RESULT_ACCEPTED, [m]
        elif cmd == px4.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result, extra = px4.MAV_RESULT_ACCEPTED, [self._encode(px4.MSG_ID_AUTOPILOT_VERSION, now)]
        elif cmd == px4.MAV_CMD_GET_HOME_POSITION:
            result, extra = px4.MAV_RESULT_ACCEPTED, [self._encode(px4.MSG_ID_HOME_POSITION, now)]
        else:
            result = px4.MAV_RESULT_UNSUPPORTED
        return [self._ack(cmd, result, msg)] + extra

    def _arm_disarm(self, now: float, p1: float, p2: float) -> int:
        force = math.isfinite(p2) and int(round(p2)) == px4.ARM_DISARM_FORCE_MAGIC
        if not math.isfinite(p1):
            return px4.MAV_RESULT_DENIED
        if round(p1) == 1:
            if self.armed:
                return px4.MAV_RESULT_ACCEPTED
            if (
                self.dialect.arm_in_external_needs_stream
                and self.role == Role.EXTERNAL
                and not self.setpoint_stream_alive(now)
                and not force
            ):
                return px4.MAV_RESULT_DENIED  # PX4: "arming denied: offboard signal lost"
            self.armed = True
            self._event(now, "armed" + (" (forced)" if force else ""))
            return px4.MAV_RESULT_ACCEPTED
        if round(p1) == 0:
            if not self.armed:
                return px4.MAV_RESULT_ACCEPTED
            landed = self._landed()
            if not landed and not force:
                return px4.MAV_RESULT_DENIED  # refused in flight unless forced
            self.armed = False
            self._event(now, "disarmed" + (" (forced, in flight)" if not landed else ""))
            return px4.MAV_RESULT_ACCEPTED
        return px4.MAV_RESULT_DENIED

    def _request_mode(self, now: float, base_mode: float, requested: Callable[[], Hashable]) -> int:
        """A mode change asked for (DO_SET_MODE, SET_MODE, NAV_LAND); ``requested`` gives the dialect's mode."""
        if not math.isfinite(base_mode):
            return px4.MAV_RESULT_DENIED
        if not int(base_mode) & px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return px4.MAV_RESULT_DENIED
        mode = requested()
        role = self.dialect.role_of(mode)
        if role == Role.EXTERNAL:
            if self.dialect.external_needs_stream and not self.setpoint_stream_alive(now):
                return px4.MAV_RESULT_TEMPORARILY_REJECTED
            self._set_mode(now, mode)
            return px4.MAV_RESULT_ACCEPTED
        if role in (Role.HOLD, Role.LAND):
            self._set_mode(now, mode)
            return px4.MAV_RESULT_ACCEPTED
        return px4.MAV_RESULT_DENIED

    def _set_interval(self, now: float, msg_id: float, interval_us: float) -> int:
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)):
            return px4.MAV_RESULT_DENIED
        mid = int(round(msg_id))
        if mid not in STREAMABLE:
            return px4.MAV_RESULT_FAILED  # PX4: no such stream
        if interval_us < 0:
            self.interval[mid] = None
        elif interval_us == 0:
            self.interval[mid] = self.default_interval[mid]
        else:
            self.interval[mid] = max(interval_us * 1e-6, 1.0 / self.options.max_stream_rate_hz)
        self._next_due[mid] = now
        return px4.MAV_RESULT_ACCEPTED

    def _request_data_stream(self, now: float, stream_id: int, rate_hz: float, start_stop: int) -> None:
        """REQUEST_DATA_STREAM: the dialect's messages of ``stream_id`` (0: all of them) at ``rate_hz``;
        ``start_stop`` 0 or a rate of 0 stops them. A dialect without data streams (PX4) ignores it."""
        streams = self.dialect.data_streams()
        ids = {m for ms in streams.values() for m in ms} if stream_id == 0 else set(streams.get(stream_id, ()))
        for mid in sorted(ids & set(self.interval)):
            if start_stop == 0 or not (math.isfinite(rate_hz) and rate_hz > 0):
                self.interval[mid] = None
            else:
                self.interval[mid] = max(1.0 / rate_hz, 1.0 / self.options.max_stream_rate_hz)
            self._next_due[mid] = now

    def _param_value(self, name: str, index: int):
        p = self.params[name]
        d = self.dialect
        return self.mav.param_value_encode(
            name.encode("ascii"), d.param_wire_value(p), d.param_type(p), len(self.params), index
        )

    def _param_read(self, name: str, index: int) -> list:
        names = list(self.params)
        if index >= 0:
            if index < len(names):
                return [self._param_value(names[index], index)]
            return []
        if name in self.params:
            return [self._param_value(name, names.index(name))]
        return []  # PX4 does not answer an unknown name; the client times out
