"""A simulated PX4 multicopter on the wire: the SITL plant behind MAVLink 2, answering as PX4 does.

``gameflight sitl MISSION --mavlink URL`` runs :func:`serve_command`. The
vehicle is system 1, component 1 (PX4's autopilot ids), and speaks what an
offboard application meets on a PX4 SITL's port 14540 (details, and what is
*not* modelled, in ``docs/simulated-vehicle.md``):

- HEARTBEAT at 1 Hz: MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, base_mode
  CUSTOM_MODE_ENABLED (| SAFETY_ARMED), custom_mode ``main << 16 | sub << 24``,
  system_status STANDBY (disarmed) or ACTIVE (armed);
- ATTITUDE_QUATERNION, ATTITUDE, LOCAL_POSITION_NED and ODOMETRY at 50 Hz (NED/FRD,
  converted from the plant's ENU/FLU by :mod:`gameflight.frames`),
  EXTENDED_SYS_STATE and SYS_STATUS at 1 Hz; rates set by
  MAV_CMD_SET_MESSAGE_INTERVAL (up to 250 Hz, -1 off, 0 default);
- a COMMAND_ACK for every COMMAND_LONG (and COMMAND_INT) addressed to it (UNSUPPORTED when
  unknown): arm/disarm (21196 forces), DO_SET_MODE into OFFBOARD (only while
  a setpoint stream of at least 2 Hz is alive, otherwise
  TEMPORARILY_REJECTED), Hold (AUTO.LOITER), Land (AUTO.LAND), NAV_LAND,
  REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION;
- SET_ATTITUDE_TARGET as PX4's ``mavlink_receiver`` handles it, plus a
  finiteness check; offboard is lost after COM_OF_LOSS_T (1 s) without a
  setpoint, and the vehicle holds;
- PARAM_REQUEST_READ / _LIST / PARAM_SET for a few parameters (MPC_THR_HOVER,
  COM_OF_LOSS_T, ...), PING echo, AUTOPILOT_VERSION, HOME_POSITION.

Two layers: :class:`SimulatedPx4` is the protocol state machine and the
vehicle's own controllers (fed messages and a clock; no sockets, so tests can
drive it directly), and :func:`serve` is the real-time socket loop around it.
Inside, everything is in the paper's frames (ENU world, FLU body, specific
thrust in m/s^2); NED/FRD exists only in the messages.
"""

from __future__ import annotations

import math
import signal
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from gameflight import frames
from gameflight.core.quat import quat_from_yaw, quat_to_rot, rot_to_quat, vee, yaw_of
from gameflight.core.state import G_STANDARD, Command, State
from gameflight.errors import InputError
from gameflight.link import px4

__all__ = ["VehicleSimOptions", "SimulatedPx4", "ServeSummary", "serve", "serve_command"]


class VehicleSimOptions(BaseModel):
    """Options of the simulated PX4 vehicle (all have PX4's defaults where PX4 has one)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    system_id: int = Field(px4.PX4_SYSTEM_ID, ge=1, le=255)
    component_id: int = Field(px4.MAV_COMP_ID_AUTOPILOT1, ge=1, le=255)
    #: the vehicle's TRUE hover throttle (normalised thrust that holds hover); None: the mission vehicle's
    true_hover_throttle: Optional[float] = Field(None, gt=0.0, lt=1.0)
    #: what PARAM MPC_THR_HOVER reports; None: the true hover throttle (a well-tuned vehicle)
    reported_hover_throttle: Optional[float] = Field(None, gt=0.0, lt=1.0)
    telemetry_rate_hz: float = Field(50.0, gt=0.0, le=250.0, description="default rate of attitude/position/odometry")
    heartbeat_rate_hz: float = Field(1.0, gt=0.0, le=50.0)
    status_rate_hz: float = Field(1.0, gt=0.0, le=50.0, description="default rate of EXTENDED_SYS_STATE and SYS_STATUS")
    max_stream_rate_hz: float = Field(250.0, gt=0.0, le=1000.0)
    com_of_loss_t_s: float = Field(px4.COM_OF_LOSS_T_DEFAULT_S, ge=0.0, le=60.0, description="COM_OF_LOSS_T, s")
    offboard_min_rate_hz: float = Field(px4.OFFBOARD_MIN_RATE_HZ, gt=0.0)
    control_rate_hz: float = Field(250.0, gt=10.0, le=2000.0, description="rate of the vehicle's own hold/land/attitude controllers")
    land_speed_m_s: float = Field(0.7, gt=0.0, le=5.0, description="MPC_LAND_SPEED")
    disarm_after_land_s: float = Field(2.0, ge=0.0, description="COM_DISARM_LAND: auto-disarm after touchdown in Land")
    hold_natural_freq_rad_s: float = Field(1.5, gt=0.0, le=10.0, description="position-hold PD: critically damped, this natural frequency")
    attitude_gain_1_s: float = Field(6.0, gt=0.0, le=50.0, description="attitude P gain: body rate = -k e_R")
    max_tilt_deg: float = Field(35.0, gt=0.0, lt=90.0)
    home_lat_deg: float = 47.397742  #: PX4 SITL's default home (Zurich)
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0


# ----------------------------------------------------------------------------- parameters
@dataclass
class _Param:
    value: float
    is_int: bool = False

    @property
    def mav_type(self) -> int:
        return px4.MAV_PARAM_TYPE_INT32 if self.is_int else px4.MAV_PARAM_TYPE_REAL32

    def wire_value(self) -> float:
        """PX4 sends INT32 parameters bytewise in the float field."""
        if self.is_int:
            return struct.unpack("<f", struct.pack("<i", int(self.value)))[0]
        return float(self.value)


def _param_id(raw: Any) -> str:
    if isinstance(raw, (bytes, bytearray)):
        raw = raw.decode("ascii", errors="ignore")
    return str(raw).split("\x00", 1)[0].strip()


# ----------------------------------------------------------------------------- setpoints
@dataclass(frozen=True)
class _Setpoint:
    """The last accepted SET_ATTITUDE_TARGET, converted to the paper's frames."""

    t: float  #: arrival, s since boot
    thrust_norm: float  #: 0..1, as sent (THROTTLE_IGNORE gives 0)
    omega_flu: Optional[np.ndarray]  #: body rates (rad/s, FLU) when the rate path is used
    yaw_rate_ignored: bool
    q_enu_flu: Optional[np.ndarray]  #: attitude when the attitude path is used
    type_mask: int


@dataclass
class SimStats:
    """Counters of the simulated vehicle."""

    received: int = 0
    sent: int = 0
    setpoints: int = 0  #: accepted SET_ATTITUDE_TARGET
    setpoints_rejected: int = 0  #: wrong target, non-finite values, or no usable path
    commands: int = 0
    by_result: dict[str, int] = field(default_factory=dict)


class SimulatedPx4:
    """The protocol state machine and the vehicle's own controllers, on top of the plant.

    Parameters
    ----------
    plant_factory : callable ``State -> Plant``
        Builds the plant from a state (it is rebuilt when the vehicle settles
        on the ground).
    initial : initial state, paper frames.
    thrust_to_tau : callable ``thrust_norm -> tau`` (m/s^2), the vehicle's true thrust model.
    g : gravity, m/s^2.
    options : :class:`VehicleSimOptions`.
    mav : a pymavlink ``MAVLink`` object used only to encode messages
        (``mav.<name>_encode``); the caller sends them.

    Every public method takes ``now``, seconds since the vehicle booted
    (monotonic), and returns the messages to send.
    """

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

    def __init__(
        self,
        plant_factory: Callable[[State], Any],
        initial: State,
        thrust_to_tau: Callable[[float], float],
        *,
        g: float = G_STANDARD,
        options: VehicleSimOptions = VehicleSimOptions(),
        mav: Any,
        hover_throttle: float = 0.5,
    ):
        self.options = options
        self.mav = mav
        self.g = float(g)
        self._plant_factory = plant_factory
        self._thrust_to_tau = thrust_to_tau
        self.plant = plant_factory(initial)
        self.t_phys = 0.0
        self.events: list[tuple[float, str]] = []
        self.armed = False
        self.mode: px4.Px4Mode = px4.HOLD
        self.landed = bool(initial.p[2] <= 1e-6)
        if not self.landed:  # a mission that starts in the air: armed and holding there
            self.armed = True
            self._event(0.0, f"starts in the air at {initial.p[2]:.2f} m: armed, holding")
        self._land_touchdown_t: Optional[float] = None
        self._hold_p = np.array(initial.p, dtype=float)
        self._hold_yaw = float(yaw_of(initial.q))
        self._setpoint: Optional[_Setpoint] = None
        self._sp_times: deque[float] = deque(maxlen=2048)
        self._command = Command(tau=0.0, omega=np.zeros(3))
        self._next_control = 0.0
        self.stats = SimStats()
        self.params: dict[str, _Param] = {
            "MPC_THR_HOVER": _Param(options.reported_hover_throttle or hover_throttle),
            "COM_OF_LOSS_T": _Param(options.com_of_loss_t_s),
            "COM_OBL_RC_ACT": _Param(5, is_int=True),  # 5 = Hold (what this vehicle does)
            "MPC_LAND_SPEED": _Param(options.land_speed_m_s),
            "MAV_SYS_ID": _Param(options.system_id, is_int=True),
        }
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

    # ------------------------------------------------------------------ properties
    @property
    def state(self) -> State:
        """True state of the plant (paper frames)."""
        return self.plant.state

    @property
    def com_of_loss_t(self) -> float:
        return float(self.params["COM_OF_LOSS_T"].value)

    def setpoint_stream_alive(self, now: float) -> bool:
        """True while setpoints arrive at least at ``offboard_min_rate_hz`` (the last is younger than one period)."""
        return self._setpoint is not None and (now - self._setpoint.t) <= 1.0 / self.options.offboard_min_rate_hz

    def setpoint_rate_hz(self, now: float) -> float:
        """Accepted setpoints per second over the last second."""
        return float(sum(1 for t in self._sp_times if now - t <= 1.0))

    def _event(self, now: float, text: str) -> None:
        self.events.append((now, text))

    def _set_mode(self, now: float, mode: px4.Px4Mode, why: str = "") -> None:
        if mode != self.mode:
            self._event(now, f"mode {self.mode.name} -> {mode.name}" + (f" ({why})" if why else ""))
        self.mode = mode
        if mode in (px4.HOLD, px4.LAND):
            st = self.state
            self._hold_p = st.p.copy()
            self._hold_yaw = float(yaw_of(st.q))
            self._land_touchdown_t = None

    # ------------------------------------------------------------------ the clock
    def update(self, now: float) -> list:
        """Advance physics and mode logic to ``now``; return the telemetry that is due."""
        self._advance(now)
        self._mode_logic(now)
        return self._due_streams(now)

    def next_wakeup(self, now: float) -> float:
        """The next time (s since boot) something is due: a stream or a control tick."""
        due = [self._next_control]
        for mid, interval in self.interval.items():
            if interval is not None:
                due.append(self._next_due[mid])
        return max(now, min(due))

    def _advance(self, now: float) -> None:
        """Integrate the plant to ``now`` in control periods, the actuator command held within each."""
        dt_ctrl = 1.0 / self.options.control_rate_hz
        guard = 0
        while self.t_phys < now - 1e-9 and guard < 100_000:
            guard += 1
            if self.t_phys >= self._next_control - 1e-12:
                self._command = self._actuator_command(self.t_phys)
                self._next_control = self.t_phys + dt_ctrl
            h = min(self._next_control, now) - self.t_phys
            if h <= 0:
                h = min(dt_ctrl, now - self.t_phys)
            self._physics_step(self._command, h)
            self.t_phys += h
        if guard >= 100_000:  # a clock jump far ahead: skip rather than spin
            self.t_phys = now

    def _physics_step(self, command: Command, h: float) -> None:
        if self.landed:
            # on the ground: stays put until the vertical thrust beats gravity
            if not self.armed or command.tau <= self.g:
                return
            self.landed = False
            self._event(self.t_phys, "takeoff")
        if not self.armed:
            command = Command(tau=0.0, omega=np.zeros(3))
        self.plant.step(command, h)
        st = self.state
        if st.p[2] <= 1e-6 and st.v[2] <= 1e-6:
            zb_z = quat_to_rot(st.q)[2, 2]
            if (not self.armed) or command.tau * zb_z <= self.g:
                self._settle_on_ground(st)

    def _settle_on_ground(self, st: State) -> None:
        """Touchdown: the ground holds the vehicle level and at rest (yaw kept)."""
        rest = State(p=np.array([st.p[0], st.p[1], 0.0]), v=np.zeros(3), q=quat_from_yaw(float(yaw_of(st.q))))
        self.plant = self._plant_factory(rest)
        self.landed = True
        self._event(self.t_phys, "on the ground")

    # ------------------------------------------------------------------ the vehicle's own control
    def _actuator_command(self, now: float) -> Command:
        """What the rate controller is asked for now (paper frames)."""
        if not self.armed:
            return Command(tau=0.0, omega=np.zeros(3))
        st = self.state
        if self.mode == px4.OFFBOARD and self._setpoint is not None:
            sp = self._setpoint
            tau = float(self._thrust_to_tau(sp.thrust_norm))
            if sp.q_enu_flu is not None:
                omega = self._attitude_rates(st.q, sp.q_enu_flu)
                return Command(tau=tau, omega=omega)
            omega = sp.omega_flu.copy()
            if sp.yaw_rate_ignored:  # PX4 makes yaw NaN: the current yaw rate is kept
                omega[2] = float(self.plant.omega_body[2])
            return Command(tau=tau, omega=omega)
        if self.mode in (px4.HOLD, px4.LAND, px4.OFFBOARD):  # (OFFBOARD before any setpoint: hold)
            if self.landed:
                return Command(tau=0.0, omega=np.zeros(3))  # idle on the ground
            return self._position_control(st, descend=(self.mode == px4.LAND))
        return Command(tau=0.0, omega=np.zeros(3))

    def _attitude_rates(self, q: np.ndarray, q_des: np.ndarray) -> np.ndarray:
        """Body rates (FLU, rad/s) towards an attitude: ``omega = -k e_R``, ``e_R = 1/2 vee(R_d^T R - R^T R_d)``."""
        r = quat_to_rot(q)
        rd = quat_to_rot(q_des)
        e_r = 0.5 * vee(rd.T @ r - r.T @ rd)
        return -self.options.attitude_gain_1_s * e_r

    def _position_control(self, st: State, descend: bool) -> Command:
        """A PD position hold (or a constant-speed descent) on the plant, paper frames.

        ``a_des = wn^2 (p_hold - p) - 2 wn v + g e_z`` (critically damped; in
        Land the vertical part is ``2 wn (-v_land - v_z)``), tilt limited,
        thrust ``tau = a_des . z_B``, attitude from (a_des, yaw_hold), rates
        from :meth:`_attitude_rates`.
        """
        wn = self.options.hold_natural_freq_rad_s
        e = self._hold_p - st.p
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
        x_c = np.array([math.cos(self._hold_yaw), math.sin(self._hold_yaw), 0.0])
        y_des = np.cross(z_des, x_c)
        y_des /= np.linalg.norm(y_des)
        x_des = np.cross(y_des, z_des)
        q_des = rot_to_quat(np.column_stack([x_des, y_des, z_des]))
        r = quat_to_rot(st.q)
        tau = float(a @ r[:, 2])
        return Command(tau=max(tau, 0.0), omega=self._attitude_rates(st.q, q_des))

    def _mode_logic(self, now: float) -> None:
        if self.mode == px4.OFFBOARD:
            last = self._setpoint.t if self._setpoint is not None else -math.inf
            if now - last > self.com_of_loss_t:
                self._set_mode(now, px4.HOLD, f"offboard lost: no setpoint for {self.com_of_loss_t:g} s")
        if self.mode == px4.LAND and self.armed and self.landed:
            if self._land_touchdown_t is None:
                self._land_touchdown_t = now
            elif now - self._land_touchdown_t >= self.options.disarm_after_land_s:
                self.armed = False
                self._event(now, "disarmed after landing")

    # ------------------------------------------------------------------ telemetry
    def _due_streams(self, now: float) -> list:
        out = []
        for mid, interval in self.interval.items():
            if interval is None or now < self._next_due[mid]:
                continue
            msg = self.build_message(mid, now)
            if msg is not None:
                out.append(msg)
            nxt = self._next_due[mid] + interval
            self._next_due[mid] = nxt if nxt > now else now + interval
        return out

    def build_message(self, msg_id: int, now: float):
        """Encode one telemetry message (None when this vehicle cannot produce it)."""
        mav = self.mav
        o = self.options
        st = self.state
        t_ms = int(now * 1000.0) & 0xFFFFFFFF
        if msg_id == px4.MSG_ID_HEARTBEAT:
            base = px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (px4.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            status = px4.MAV_STATE_ACTIVE if self.armed else px4.MAV_STATE_STANDBY
            return mav.heartbeat_encode(px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4, base, self.mode.custom_mode, status, 3)
        q_ned_frd = frames.q_enu_flu_to_ned_frd(st.q)  # continuous in time, as the plant's q
        omega_frd = frames.flu_to_frd(self.plant.omega_body)
        if msg_id == px4.MSG_ID_ATTITUDE_QUATERNION:
            w, x, y, z = (float(c) for c in q_ned_frd)
            return mav.attitude_quaternion_encode(t_ms, w, x, y, z, *(float(c) for c in omega_frd), [0.0, 0.0, 0.0, 0.0])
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
            if self.landed:
                landed = px4.MAV_LANDED_STATE_ON_GROUND
            elif self.mode == px4.LAND:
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
                0.0, 0.0, 0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0, 0.0, 0.0,
                int(now * 1e6),
            )
        if msg_id == px4.MSG_ID_ATTITUDE_TARGET:
            sp = self._setpoint
            if sp is None:
                return None
            rates_frd = frames.flu_to_frd(sp.omega_flu) if sp.omega_flu is not None else np.zeros(3)
            q_sp = frames.q_enu_flu_to_ned_frd(sp.q_enu_flu) if sp.q_enu_flu is not None else np.array([1.0, 0, 0, 0])
            return mav.attitude_target_encode(t_ms, sp.type_mask, [float(c) for c in q_sp], *(float(c) for c in rates_frd), float(sp.thrust_norm))
        if msg_id == px4.MSG_ID_AUTOPILOT_VERSION:
            caps = (
                px4.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | px4.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | px4.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | px4.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            )
            version = (1 << 24) | (15 << 16) | (0 << 8) | 255  # reported as PX4 v1.15.0, official
            custom = [ord(c) for c in "gameflt\0"]
            return mav.autopilot_version_encode(caps, version, version, 0, 0, custom, custom, [0] * 8, 0, 0, 0x6761_6D65_666C_7431)
        return None

    # ------------------------------------------------------------------ input
    def _for_me(self, target_system: int, target_component: int) -> bool:
        o = self.options
        return target_system in (0, o.system_id) and target_component in (0, o.component_id)

    def handle(self, msg, now: float) -> list:
        """Process one received message at ``now``; return the replies."""
        self._advance(now)  # the old command held until this message arrived
        self._mode_logic(now)  # (an offboard loss is decided before a late setpoint can refresh it)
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
            main, sub = px4.decode_custom_mode(msg.custom_mode)
            result = self._do_set_mode(now, msg.base_mode, main, sub)
            return [self._ack(px4.MAV_CMD_DO_SET_MODE, result, msg)]
        if mtype == "PARAM_REQUEST_READ":
            if not self._for_me(msg.target_system, msg.target_component):
                return []
            return self._param_read(_param_id(msg.param_id), int(msg.param_index))
        if mtype == "PARAM_REQUEST_LIST":
            if not self._for_me(msg.target_system, msg.target_component):
                return []
            names = list(self.params)
            return [self._param_value(n, i) for i, n in enumerate(names)]
        if mtype == "PARAM_SET":
            if not self._for_me(msg.target_system, msg.target_component):
                return []
            name = _param_id(msg.param_id)
            if name not in self.params or not math.isfinite(float(msg.param_value)):
                return []
            p = self.params[name]
            p.value = int(round(msg.param_value)) if p.is_int else float(msg.param_value)
            self._event(now, f"param {name} = {p.value:g}")
            return [self._param_value(name, list(self.params).index(name))]
        if mtype == "PING":
            if msg.target_system == 0 and msg.target_component == 0:
                return [self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())]
            return []
        return []

    def _handle_set_attitude_target(self, msg, now: float) -> None:
        """SET_ATTITUDE_TARGET as PX4's mavlink_receiver, plus a finiteness check.

        Target sys/comp must match or be 0. ``attitude = !(mask & 128)``;
        ``rates = !(mask & 1) && !(mask & 2)`` (the yaw bit alone keeps the
        current yaw rate); THROTTLE_IGNORE leaves thrust 0. A message with a
        non-finite field, or with neither path, is dropped and is no proof of
        life. An accepted one is proof of life; it drives the vehicle only in
        OFFBOARD (and armed).
        """
        if not self._for_me(msg.target_system, msg.target_component):
            self.stats.setpoints_rejected += 1
            return
        mask = int(msg.type_mask)
        values = [float(c) for c in msg.q] + [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust]
        if not all(math.isfinite(v) for v in values):
            self.stats.setpoints_rejected += 1
            return
        use_attitude = not (mask & px4.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE)
        use_rates = not (mask & px4.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE) and not (
            mask & px4.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
        )
        q_enu_flu = None
        if use_attitude:
            q = np.array([float(c) for c in msg.q])
            n = float(np.linalg.norm(q))
            if n < 0.5:  # not a rotation: PX4 would publish garbage; refuse it
                self.stats.setpoints_rejected += 1
                return
            q_enu_flu = frames.q_ned_frd_to_enu_flu(q / n)
        elif not use_rates:
            self.stats.setpoints_rejected += 1
            return
        thrust = 0.0 if mask & px4.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE else float(np.clip(msg.thrust, 0.0, 1.0))
        omega_flu = frames.frd_to_flu([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate]) if use_rates else None
        self._setpoint = _Setpoint(
            t=now,
            thrust_norm=thrust,
            omega_flu=omega_flu,
            yaw_rate_ignored=bool(mask & px4.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE),
            q_enu_flu=q_enu_flu,
            type_mask=mask,
        )
        self._sp_times.append(now)
        self.stats.setpoints += 1
        if self.mode == px4.OFFBOARD and self.armed:
            # the new setpoint acts at once (PX4's rate controller picks it up on its next cycle)
            self._command = self._actuator_command(now)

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
            result = self._do_set_mode(now, p[0], p[1], p[2])
        elif cmd == px4.MAV_CMD_NAV_LAND:
            result = self._do_set_mode(now, px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4.LAND.main, px4.LAND.sub)
        elif cmd == px4.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(now, p[0], p[1])
        elif cmd == px4.MAV_CMD_REQUEST_MESSAGE:
            m = self.build_message(int(round(p[0])), now) if math.isfinite(p[0]) else None
            if m is None:
                result = px4.MAV_RESULT_UNSUPPORTED
            else:
                result, extra = px4.MAV_RESULT_ACCEPTED, [m]
        elif cmd == px4.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result, extra = px4.MAV_RESULT_ACCEPTED, [self.build_message(px4.MSG_ID_AUTOPILOT_VERSION, now)]
        elif cmd == px4.MAV_CMD_GET_HOME_POSITION:
            result, extra = px4.MAV_RESULT_ACCEPTED, [self.build_message(px4.MSG_ID_HOME_POSITION, now)]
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
            if self.mode == px4.OFFBOARD and not self.setpoint_stream_alive(now) and not force:
                return px4.MAV_RESULT_DENIED  # "arming denied: offboard signal lost"
            self.armed = True
            self._event(now, "armed" + (" (forced)" if force else ""))
            return px4.MAV_RESULT_ACCEPTED
        if round(p1) == 0:
            if not self.armed:
                return px4.MAV_RESULT_ACCEPTED
            if not self.landed and not force:
                return px4.MAV_RESULT_DENIED  # PX4 refuses to disarm in flight unless forced
            self.armed = False
            self._event(now, "disarmed" + (" (forced, in flight)" if not self.landed else ""))
            return px4.MAV_RESULT_ACCEPTED
        return px4.MAV_RESULT_DENIED

    def _do_set_mode(self, now: float, base_mode: float, main: float, sub: float) -> int:
        if not all(math.isfinite(v) for v in (base_mode, main, sub)):
            return px4.MAV_RESULT_DENIED
        if not int(base_mode) & px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return px4.MAV_RESULT_DENIED
        mode = px4.Px4Mode(int(round(main)), int(round(sub)))
        if mode == px4.OFFBOARD:
            if not self.setpoint_stream_alive(now):
                return px4.MAV_RESULT_TEMPORARILY_REJECTED
            self._set_mode(now, mode)
            return px4.MAV_RESULT_ACCEPTED
        if mode in (px4.HOLD, px4.LAND):
            self._set_mode(now, mode)
            return px4.MAV_RESULT_ACCEPTED
        return px4.MAV_RESULT_DENIED

    def _set_interval(self, now: float, msg_id: float, interval_us: float) -> int:
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)):
            return px4.MAV_RESULT_DENIED
        mid = int(round(msg_id))
        if mid not in self.STREAMABLE:
            return px4.MAV_RESULT_FAILED  # PX4: no such stream
        if interval_us < 0:
            self.interval[mid] = None
        elif interval_us == 0:
            self.interval[mid] = self.default_interval[mid]
        else:
            self.interval[mid] = max(interval_us * 1e-6, 1.0 / self.options.max_stream_rate_hz)
        self._next_due[mid] = now
        return px4.MAV_RESULT_ACCEPTED

    def _param_value(self, name: str, index: int):
        p = self.params[name]
        return self.mav.param_value_encode(name.encode("ascii"), p.wire_value(), p.mav_type, len(self.params), index)

    def _param_read(self, name: str, index: int) -> list:
        names = list(self.params)
        if index >= 0:
            if index < len(names):
                return [self._param_value(names[index], index)]
            return []
        if name in self.params:
            return [self._param_value(name, names.index(name))]
        return []  # PX4 does not answer an unknown name; the client times out


# ----------------------------------------------------------------------------- building from a mission
def build_vehicle_sim(mission, options: VehicleSimOptions, mav, *, disturbance: str | None = None, rng=None) -> SimulatedPx4:
    """A :class:`SimulatedPx4` for a loaded mission: its vehicle, gravity, plant options, initial state and disturbance.

    The plant saturates at thrust 0..1 (PX4 clips there) mapped with the TRUE
    hover throttle, and at the vehicle file's body-rate limits. A disturbance given as a fraction of the nominal peak rates
    needs the schedule, so the mission is planned for it.
    """
    from gameflight.config.disturbance import preset
    from gameflight.config.disturbance import build_disturbance
    from gameflight.sim.plant import Plant

    vehicle = mission.vehicle_config
    if vehicle is None:
        raise InputError("the mission has no resolved vehicle (load it with gameflight.config.mission.load_mission)")
    g = mission.g
    hover_assumed = vehicle.thrust.hover()
    hover_true = options.true_hover_throttle or hover_assumed
    # physical limits: motors off to full thrust (the vehicle file's min/max throttle bound what a flyer sends)
    true_thrust = vehicle.thrust.model_copy(update={"hover_throttle": float(hover_true), "min_throttle": 0.0, "max_throttle": 1.0})
    true_vehicle = vehicle.model_copy(update={"thrust": true_thrust})
    sitl = mission.sitl
    dcfg = preset(disturbance) if disturbance else sitl.disturbance_config()
    u_nom = None
    if dcfg.body_rate_bias is not None and dcfg.body_rate_bias.rad_s is None:
        from gameflight.planner import plan

        u_nom = plan(mission).u_nom
    if rng is None:
        rng = np.random.default_rng(sitl.seed)
    dist = build_disturbance(dcfg, u_nom=u_nom, rng=rng)
    init = sitl.initial_state
    initial = State(p=np.array(init.position, float), v=np.array(init.velocity, float), q=np.array(init.quaternion, float))

    def plant_factory(state: State) -> Plant:
        return Plant(sitl.plant, state, g=g, vehicle=true_vehicle, disturbance=dist, rng=rng)

    def thrust_to_tau(thrust_norm: float) -> float:
        return float(true_thrust.throttle_to_tau(thrust_norm, g))

    return SimulatedPx4(plant_factory, initial, thrust_to_tau, g=g, options=options, mav=mav, hover_throttle=float(hover_true))


# ----------------------------------------------------------------------------- the real-time loop
@dataclass
class ServeSummary:
    """What a :func:`serve` run did."""

    duration_s: float
    received: int
    sent: int
    setpoints: int
    setpoints_rejected: int
    commands: int
    final_mode: str
    armed: bool
    final_position_enu: tuple[float, float, float]
    stopped_by: str  #: "duration", "signal" or "stop"
    max_loop_lag_ms: float  #: worst lateness of a wakeup against its deadline
    bad: int = 0  #: datagrams dropped by the link: undecodable (CRC, framing) or failing the signature check


def serve(
    mission,
    url: str,
    *,
    options: VehicleSimOptions = VehicleSimOptions(),
    duration: float | None = None,
    signing_key: bytes | None = None,
    disturbance: str | None = None,
    seed: int | None = None,
    stop: threading.Event | None = None,
    on_event: Callable[[float, str], None] | None = None,
    on_status: Callable[[SimulatedPx4, float], None] | None = None,
    status_period_s: float = 0.5,
) -> ServeSummary:
    """Run the simulated vehicle in real time on ``url`` until ``duration``, a signal, or ``stop``.

    The clock is ``time.monotonic()`` from the start (the vehicle's boot).
    SIGINT and SIGTERM end the loop cleanly when called from the main thread.
    """
    from gameflight.link.connection import MavConnection

    conn = MavConnection(url, source_system=options.system_id, source_component=options.component_id, signing_key=signing_key)
    rng = np.random.default_rng(mission.sitl.seed if seed is None else seed)
    sim = build_vehicle_sim(mission, options, conn.mav, disturbance=disturbance, rng=rng)
    stop = stop or threading.Event()
    stopped_by = ["stop"]
    old_handlers = {}

    def _on_signal(signum, _frame):
        stopped_by[0] = "signal"
        stop.set()

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old_handlers[sig] = signal.signal(sig, _on_signal)
    boot = time.monotonic()
    n_events = 0
    next_status = 0.0
    max_lag = 0.0
    try:
        while not stop.is_set():
            now = time.monotonic() - boot
            if duration is not None and now >= duration:
                stopped_by[0] = "duration"
                break
            for m in sim.update(now):
                conn.send(m)
                sim.stats.sent += 1
            wake = sim.next_wakeup(now)
            if duration is not None:
                wake = min(wake, duration)
            timeout = max(0.0, wake - (time.monotonic() - boot))
            msg = conn.recv(timeout=min(timeout, 0.1))
            while msg is not None:
                for reply in sim.handle(msg, time.monotonic() - boot):
                    conn.send(reply)
                    sim.stats.sent += 1
                msg = conn.recv(0.0)
            late = (time.monotonic() - boot) - wake
            if now > 1.0 and late > max_lag:  # the first second includes imports warming up
                max_lag = late
            if on_event is not None:
                while n_events < len(sim.events):
                    on_event(*sim.events[n_events])
                    n_events += 1
            if on_status is not None and now >= next_status:
                on_status(sim, now)
                next_status = now + status_period_s
    finally:
        for sig, h in old_handlers.items():
            signal.signal(sig, h)
        conn.close()
    st = sim.state
    return ServeSummary(
        duration_s=time.monotonic() - boot,
        received=sim.stats.received,
        sent=conn.stats.sent,
        setpoints=sim.stats.setpoints,
        setpoints_rejected=sim.stats.setpoints_rejected,
        commands=sim.stats.commands,
        final_mode=sim.mode.name,
        armed=sim.armed,
        final_position_enu=tuple(float(c) for c in st.p),
        stopped_by=stopped_by[0],
        max_loop_lag_ms=max(0.0, max_lag) * 1e3,
        bad=conn.stats.bad,
    )


def _status_text(sim: SimulatedPx4, now: float) -> str:
    p = sim.state.p
    return (
        f"t {now:7.1f} s | {sim.mode.name:<11} {'ARMED' if sim.armed else 'disarmed':<8} | "
        f"p_enu [{p[0]:6.2f} {p[1]:6.2f} {p[2]:6.2f}] m | setpoints {sim.setpoint_rate_hz(now):5.0f} Hz | "
        f"rx {sim.stats.received} tx {sim.stats.sent}"
    )


def _parse_signing_key(key: str | bytes | None) -> bytes | None:
    """64 hex digits, a key file (the format of ``fly --signing-key``: docs/safety.md), or a passphrase (SHA-256)."""
    if key is None or isinstance(key, bytes):
        return key
    text = str(key).strip()
    if Path(text).is_file():
        from gameflight.link.connection import load_signing_key

        return load_signing_key(text)
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    from gameflight.link.connection import signing_key_from_passphrase

    return signing_key_from_passphrase(text)


def serve_command(mission, url: str, console, **options) -> ServeSummary:
    """The ``gameflight sitl MISSION --mavlink URL`` command: serve the vehicle, print events and a summary.

    ``mission`` is a path or a loaded mission. Options: ``duration`` (s),
    ``signing_key`` (64 hex digits or a passphrase), ``disturbance`` (a preset
    name), and any :class:`VehicleSimOptions` field (e.g.
    ``true_hover_throttle``); unknown or ``None`` options are ignored only when None.
    """
    from gameflight.config.mission import load_mission

    if isinstance(mission, (str, Path)):
        mission = load_mission(mission)
    duration = options.pop("duration", None)
    key = _parse_signing_key(options.pop("signing_key", None))
    disturbance = options.pop("disturbance", None)
    seed = options.pop("seed", None)
    sim_fields = {k: v for k, v in options.items() if v is not None}
    unknown = set(sim_fields) - set(VehicleSimOptions.model_fields)
    if unknown:
        raise InputError(f"unknown simulated-vehicle option(s): {', '.join(sorted(unknown))}")
    from pydantic import ValidationError

    from gameflight.link.connection import parse_url

    parse_url(url)  # a bad URL is refused before anything is printed
    try:
        sim_options = VehicleSimOptions(**sim_fields)
    except ValidationError as exc:
        details = "; ".join(f"{'.'.join(str(x) for x in e['loc'])}: {e['msg']}" for e in exc.errors())
        raise InputError(f"bad simulated-vehicle option: {details}") from None

    hover = sim_options.true_hover_throttle or mission.vehicle_config.thrust.hover()
    console.print(
        f"[bold]simulated PX4 vehicle[/] sys {sim_options.system_id} comp {sim_options.component_id} on [cyan]{url}[/] "
        f"(MAVLink 2{', signed' if key else ''}) | mission {mission.name} | true hover throttle {hover:.3f} | "
        f"telemetry {sim_options.telemetry_rate_hz:g} Hz" + (f" | {duration:g} s" if duration else " | Ctrl-C to stop")
    )

    def on_event(t: float, text: str) -> None:
        console.print(f"[dim]{t:8.2f} s[/] {text}")

    live = None
    on_status = None
    if getattr(console, "is_terminal", False):
        from rich.live import Live
        from rich.text import Text

        live = Live(Text(""), console=console, refresh_per_second=4, transient=True)
        live.start()

        def on_status(sim: SimulatedPx4, now: float) -> None:
            live.update(Text(_status_text(sim, now)))

    try:
        summary = serve(mission, url, options=sim_options, duration=duration, signing_key=key, disturbance=disturbance,
                        seed=seed, on_event=on_event, on_status=on_status)
    finally:
        if live is not None:
            live.stop()
    p = summary.final_position_enu
    console.print(
        f"stopped ({summary.stopped_by}) after {summary.duration_s:.1f} s: {summary.final_mode}, "
        f"{'armed' if summary.armed else 'disarmed'}, p_enu [{p[0]:.2f} {p[1]:.2f} {p[2]:.2f}] m | "
        f"received {summary.received} (dropped undecodable or unsigned {summary.bad}), sent {summary.sent}, setpoints {summary.setpoints} "
        f"(rejected {summary.setpoints_rejected}), commands {summary.commands} | worst loop lag {summary.max_loop_lag_ms:.1f} ms"
    )
    return summary
