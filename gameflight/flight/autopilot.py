"""The flyer's side of the MAVLink link: set-up requests, event dispatch, setpoints out.

Built on :class:`gameflight.link.connection.MavConnection` (the one pymavlink
adapter). :class:`AutopilotLink` is what :func:`gameflight.flight.loop.run_flight`
drives: ``poll()`` reads everything pending and hands heartbeats, ACKs and
telemetry poses to the session; ``send_setpoint`` sends SET_ATTITUDE_TARGET
(type_mask 128: body rates FRD rad/s and normalised thrust, q identity).
The blocking set-up steps that precede the real-time loop live here too:
waiting for the heartbeat, SET_MESSAGE_INTERVAL, reading a parameter (the
dialect names it: PX4's MPC_THR_HOVER).

:class:`AutopilotLink` and :class:`gameflight.flight.mavsdk_backend.MavsdkLink`
have the same interface; :mod:`gameflight.services.fly` assembles a flight
over either.
"""

from __future__ import annotations

import math
import time

from gameflight import frames
from gameflight.core.quat import quat_to_rot
from gameflight.errors import LinkError
from gameflight.flight.failsafe import Setpoint
from gameflight.link import px4
from gameflight.link.arrival import arrival_monotonic
from gameflight.link.connection import ack_addressed_to
from gameflight.link.dialects import autopilot_name
from gameflight.pose.base import Pose
from gameflight.pose.mavlink import MavlinkPoseSource

__all__ = ["AutopilotLink", "TELEMETRY_MESSAGES"]

#: message ids whose rate is asked for each ``mavlink_pose`` mode
TELEMETRY_MESSAGES = {
    "local_position": (px4.MSG_ID_LOCAL_POSITION_NED, px4.MSG_ID_ATTITUDE_QUATERNION),
    "odometry": (px4.MSG_ID_ODOMETRY,),
}


class AutopilotLink:
    """One autopilot behind a :class:`MavConnection`.

    Parameters
    ----------
    conn : MavConnection
    mavlink_pose : MavlinkPoseSource, optional
        Fed with the autopilot's telemetry when the pose comes from MAVLink.
    clock : callable
        Monotonic clock (s) used to stamp every received message. With the real one
        (``time.monotonic``) a UDP message is stamped with its datagram's arrival in the
        kernel (:mod:`gameflight.link.arrival`), so telemetry that waited in the socket
        while the flyer was stopped carries its real age; a simulated clock stamps at read.

    The session (an object with ``on_heartbeat(now, base_mode, custom_mode)``
    and ``on_ack(now, command, result)``, i.e. a
    :class:`~gameflight.flight.session.Session`) is attached with
    :meth:`attach` once it exists; only messages from the autopilot's system
    reach it, and only HEARTBEATs from its component.
    """

    #: appended to the set-up messages that name the autopilot ("" here, " (MAVSDK)" there)
    tag = ""
    #: no setpoint's thrust is sent below this (normalised; the dialect's ``thrust_floor_norm``, set by the assembly)
    thrust_floor_norm = 0.0

    def __init__(self, conn, mavlink_pose: MavlinkPoseSource | None = None, clock=time.monotonic):
        self.conn = conn
        self.mavlink_pose = mavlink_pose
        self.clock = clock
        #: stamp messages with the kernel's arrival time (only on the real monotonic clock)
        self._arrival_stamps = clock is time.monotonic and bool(getattr(conn, "kernel_timestamps", False))
        self.target: tuple[int, int] | None = None
        self.events = None
        self.last_heartbeat = None
        self.t_boot = clock()
        self.forwarded = 0
        self.foreign_acks = 0  #: COMMAND_ACKs from the autopilot addressed to someone else (ignored)
        self.commands_sent: set[int] = set()  #: MAV_CMD ids fly sent (an ACK for another one is an intruder's)
        self._next_forward = -math.inf
        conn.listeners.append(self._dispatch)

    def attach(self, events) -> None:
        self.events = events
        if self.last_heartbeat is not None:
            t, hb = self.last_heartbeat
            events.on_heartbeat(t, hb.base_mode, hb.custom_mode)

    # ------------------------------------------------------------------ receiving
    def _from_autopilot(self, msg) -> bool:
        return self.target is not None and (msg.get_srcSystem(), msg.get_srcComponent()) == self.target

    def _arrived(self) -> float:
        """The monotonic instant the message being dispatched arrived (the kernel's stamp, else now)."""
        if self._arrival_stamps:
            return arrival_monotonic(self.conn.last_arrival_wall_s)
        return self.clock()

    def _dispatch(self, msg) -> None:
        now = self._arrived()
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if self._from_autopilot(msg):
                self.last_heartbeat = (now, msg)
                if self.events is not None:
                    self.events.on_heartbeat(now, msg.base_mode, msg.custom_mode)
            return
        if self.target is not None and msg.get_srcSystem() != self.target[0]:
            return
        if kind == "COMMAND_ACK":
            source = (self.conn.mav.srcSystem, self.conn.mav.srcComponent)
            if not ack_addressed_to(msg, source):
                self.foreign_acks += 1  # another ground station's answer: not ours (flight/watch.py)
                return
            if self.events is None:
                return
            if msg.command not in self.commands_sent and hasattr(self.events, "on_intruder"):
                self.events.on_intruder(
                    now, f"a COMMAND_ACK for command {msg.command} fly never sent, addressed to fly: another controller"
                )
                return
            self.events.on_ack(now, msg.command, msg.result)
        elif self.mavlink_pose is not None:
            self.mavlink_pose.feed(msg, now)

    def fileno(self) -> int | None:
        return self.conn.fileno()

    def poll(self) -> None:
        """Read and dispatch every message pending now."""
        self.conn.drain()

    # ------------------------------------------------------------------ set-up (blocking, before the loop)
    def wait_heartbeat(
        self, timeout_s: float, probe_timeout_s: float = 0.25, probe_max_s: float = 2.0, announce: bool = False
    ):
        """Wait for an autopilot (component 1) that answers, and take its ids as the target; :class:`LinkError`
        on timeout, naming what was heard and what did not answer.

        A HEARTBEAT alone proves nothing (on an unsigned link anyone can send one, e.g. system 42 before the
        vehicle): its sender is taken only once it answers a PARAM_REQUEST_READ of parameter index 0 with a
        PARAM_VALUE from the same ids. Each sender heard is asked in turn (the least asked first) until one
        answers or ``timeout_s`` is over, each try waiting twice as long as the last (``probe_timeout_s``
        doubling up to ``probe_max_s``): a lost PARAM_VALUE or a loaded machine costs a retry, not the flight.
        ``announce``: send our own HEARTBEAT about once a second meanwhile (a vehicle listening on udpin
        answers only a peer it has heard; MAVSDK does the same).
        """
        deadline = time.monotonic() + timeout_s
        heard: dict[tuple[int, int], dict] = {}  # every heartbeat's sender: count, type, autopilot, probes

        def collect(m) -> None:
            if m.get_type() != "HEARTBEAT":
                return
            ids = (m.get_srcSystem(), m.get_srcComponent())
            h = heard.setdefault(ids, {"count": 0, "probes": 0, "first": len(heard)})
            h["count"] += 1
            h["type"], h["autopilot"], h["last"] = int(m.type), int(m.autopilot), m

        def candidates() -> list[tuple[int, int]]:
            ok = [
                ids
                for ids, h in heard.items()
                if ids[1] == px4.MAV_COMP_ID_AUTOPILOT1 and h["autopilot"] != px4.MAV_AUTOPILOT_INVALID
            ]
            return sorted(ok, key=lambda ids: (heard[ids]["probes"], heard[ids]["first"]))

        self.conn.listeners.append(collect)
        next_announce = time.monotonic()
        try:
            while True:
                if announce and time.monotonic() >= next_announce:
                    self.conn.send_heartbeat()
                    next_announce = time.monotonic() + 1.0
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise LinkError(self._no_autopilot(timeout_s, heard, candidates()))
                found = candidates()
                if not found:
                    self.conn.recv_match("HEARTBEAT", timeout=min(remaining, 0.1))  # (collected by the listener)
                    continue
                ids = found[0]
                h = heard[ids]
                wait_s = min(probe_max_s, probe_timeout_s * 2.0 ** h["probes"], remaining)
                h["probes"] += 1
                if self._answers(ids, wait_s):
                    break
        finally:
            self.conn.listeners.remove(collect)
        self.target = ids
        hb = heard[ids]["last"]
        self.last_heartbeat = (self.clock(), hb)
        return hb

    def _no_autopilot(self, timeout_s: float, heard: dict, found: list) -> str:
        """The error of :meth:`wait_heartbeat`: what was heard, and which autopilot did not answer."""

        def who(ids) -> str:
            h = heard[ids]
            n = h["count"]
            return (
                f"{n} heartbeat{'s' if n != 1 else ''} from system {ids[0]} component {ids[1]} "
                f"(MAV_TYPE {h['type']}, {autopilot_name(h['autopilot'])})"
            )

        others = [ids for ids in heard if ids not in found]
        also = f"; also heard (not an autopilot): {', '.join(who(i) for i in others)}" if others else ""
        if not found:
            return f"no autopilot heartbeat on {self.conn.endpoint} within {timeout_s:g} s{also}"
        silent = "; ".join(
            f"{who(ids)}, which did not answer {heard[ids]['probes']} parameter read"
            f"{'s' if heard[ids]['probes'] != 1 else ''} (PARAM_REQUEST_READ index 0)"
            for ids in found
        )
        return f"no autopilot answered on {self.conn.endpoint} within {timeout_s:g} s: heard {silent}{also}"

    def _answers(self, ids: tuple[int, int], timeout_s: float) -> bool:
        """Whether the system ``ids`` answers PARAM_REQUEST_READ(index 0) with a PARAM_VALUE of its own."""
        self.conn.mav.param_request_read_send(ids[0], ids[1], b"", 0)
        msg = self.conn.recv_match(
            "PARAM_VALUE",
            timeout=timeout_s,
            condition=lambda m: (m.get_srcSystem(), m.get_srcComponent()) == ids,
        )
        return msg is not None

    def command(self, command: int, *params: float, timeout_s: float = 0.5, retries: int = 3) -> int:
        """COMMAND_LONG and wait for its ACK (blocking): the MAV_RESULT."""
        self.commands_sent.add(int(command))
        return self.conn.command_long(
            self.target[0], self.target[1], command, *params, timeout=timeout_s, retries=retries
        )

    def set_message_rate(self, msg_id: int, rate_hz: float, timeout_s: float = 0.5, retries: int = 3) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL(msg_id, 1e6 / rate_hz microseconds)."""
        return self.command(
            px4.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 1e6 / float(rate_hz), timeout_s=timeout_s, retries=retries
        )

    def request_telemetry(self, mode: str, rate_hz: float, timeout_s: float = 0.5, retries: int = 3) -> list[str]:
        """Ask for the pose messages of ``mode`` (:data:`TELEMETRY_MESSAGES`) at ``rate_hz``.

        Not essential (at the autopilot's own rate the pose is older, and the
        pose timeout watches it): returns one warning per message whose rate
        was not set, instead of raising.
        """
        warnings = []
        for msg_id in TELEMETRY_MESSAGES[mode]:
            try:
                res = px4.result_name(self.set_message_rate(msg_id, rate_hz, timeout_s, retries))
            except LinkError as exc:
                res = str(exc)
            if res != px4.result_name(px4.MAV_RESULT_ACCEPTED):
                warnings.append(f"telemetry rate for message {msg_id} not set ({res}); flying at the autopilot's rate")
        return warnings

    def read_param(self, name: str, timeout_s: float = 1.0, retries: int = 3) -> float:
        """PARAM_REQUEST_READ by name; the PARAM_VALUE's float, or :class:`LinkError`."""
        for _ in range(max(1, retries)):
            self.conn.mav.param_request_read_send(self.target[0], self.target[1], name.encode("ascii"), -1)

            def match(m):
                pid = m.param_id.decode("ascii", "ignore") if isinstance(m.param_id, bytes) else m.param_id
                return pid.rstrip("\x00") == name

            msg = self.conn.recv_match("PARAM_VALUE", timeout=timeout_s, condition=match)
            if msg is not None:
                value = float(msg.param_value)
                if not math.isfinite(value):
                    raise LinkError(f"the autopilot reported {name} = {value}")
                return value
        raise LinkError(f"the autopilot did not answer PARAM_REQUEST_READ {name} ({retries} tries of {timeout_s:g} s)")

    def set_param(self, name: str, value: float, param_type: int, timeout_s: float = 1.0, retries: int = 3) -> float:
        """PARAM_SET by name; the value of the PARAM_VALUE the autopilot answers with, or :class:`LinkError`.

        ``param_type`` is the MAV_PARAM_TYPE (6 INT32, 9 REAL32); the value goes in the float field as a plain
        number (ArduPilot's encoding). The caller checks the answer (and may read it back).
        """
        for _ in range(max(1, retries)):
            self.conn.mav.param_set_send(self.target[0], self.target[1], name.encode("ascii"), float(value), param_type)

            def match(m):
                pid = m.param_id.decode("ascii", "ignore") if isinstance(m.param_id, bytes) else m.param_id
                return pid.rstrip("\x00") == name

            msg = self.conn.recv_match("PARAM_VALUE", timeout=timeout_s, condition=match)
            if msg is not None:
                return float(msg.param_value)
        raise LinkError(f"the autopilot did not answer PARAM_SET {name} ({retries} tries of {timeout_s:g} s)")

    # ------------------------------------------------------------------ sending
    def time_boot_ms(self) -> int:
        return int((self.clock() - self.t_boot) * 1e3) & 0xFFFFFFFF

    def send_setpoint(self, sp: Setpoint, target: tuple[int, int] | None = None) -> None:
        """SET_ATTITUDE_TARGET, type_mask 128 (ATTITUDE_IGNORE): body rates FRD (rad/s) + thrust (0..1)."""
        if not sp.is_finite():  # the shaper already refused these; never let one out
            raise ValueError("refusing to send a non-finite setpoint")
        tsys, tcomp = target or self.target
        w = sp.omega_frd
        self.conn.mav.set_attitude_target_send(
            self.time_boot_ms(),
            tsys,
            tcomp,
            px4.TYPE_MASK_BODY_RATES_THRUST,
            [1.0, 0.0, 0.0, 0.0],
            float(w[0]),
            float(w[1]),
            float(w[2]),
            max(float(sp.thrust_norm), self.thrust_floor_norm),
        )

    def send_command(self, request, target: tuple[int, int] | None = None) -> None:
        tsys, tcomp = target or self.target
        self.commands_sent.add(int(request.command))
        self.conn.command_long_send(tsys, tcomp, request.command, *request.params, confirmation=request.attempt)

    def send_heartbeat(self) -> None:
        self.conn.send_heartbeat()

    def forward_pose(self, pose: Pose, rate_hz: float) -> None:
        """ODOMETRY (#331) with estimator type VISION, so the autopilot's EKF sees the external pose.

        frame_id LOCAL_NED, child_frame_id BODY_FRD; position NED, attitude
        FRD->NED, velocity rotated into the body (FRD) as PX4 reads it with a
        BODY_FRD child frame; covariances unknown (NaN first element).
        """
        now = self.clock()
        if now < self._next_forward:
            return
        # next slot on a fixed grid (poses arriving at another rate do not pull the average down)
        self._next_forward = (
            max(self._next_forward + 1.0 / rate_hz, now - 0.5 / rate_hz)
            if math.isfinite(self._next_forward)
            else now + 1.0 / rate_hz
        )
        p_ned = frames.enu_to_ned(pose.p)
        q_ned_frd = frames.q_enu_flu_to_ned_frd(pose.q)
        v_frd = frames.flu_to_frd(quat_to_rot(pose.q).T @ pose.v)
        cov = [math.nan] + [0.0] * 20
        tsys, tcomp = self.target
        self.conn.mav.odometry_send(
            int(pose.t * 1e6),
            px4.MAV_FRAME_LOCAL_NED,
            px4.MAV_FRAME_BODY_FRD,
            *map(float, p_ned),
            [float(x) for x in q_ned_frd],
            *map(float, v_frd),
            math.nan,
            math.nan,
            math.nan,
            cov,
            cov,
            0,
            px4.MAV_ESTIMATOR_TYPE_VISION,
            0,
        )
        self.forwarded += 1

    @property
    def tlog_errors(self) -> int:
        """tlog writes that failed (a full disk): the tlog stopped at the first, the flight did not."""
        return self.conn.stats.tlog_errors

    def stats_dict(self) -> dict:
        s = self.conn.stats
        return {
            "sent": s.sent,
            "received": s.received,
            "bad": s.bad,
            "forwarded": self.forwarded,
            "foreign_acks": self.foreign_acks,
        }

    def close(self) -> None:
        """Close the connection (and its tlog)."""
        self.conn.close()
