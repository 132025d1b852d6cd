"""The autopilot's own estimate as a pose source (``fly.pose: mavlink``), fed by the flight loop."""

from __future__ import annotations

import numpy as np

from gameflight import frames
from gameflight.core.quat import quat_to_rot
from gameflight.errors import InputError
from gameflight.link.pose_wire import is_unit_quaternion
from gameflight.pose.base import Pose, PoseStats
from gameflight.pose.gate import PoseGate, SourceClock

__all__ = ["MavlinkPoseSource"]


def _rates_flu(msg) -> np.ndarray | None:
    """rollspeed, pitchspeed, yawspeed (body FRD, rad/s) of ATTITUDE_QUATERNION or ODOMETRY as body FLU rates;
    None when any is not finite (ODOMETRY sends NaN for unknown)."""
    omega_frd = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=float)
    return frames.frd_to_flu(omega_frd) if np.all(np.isfinite(omega_frd)) else None


class MavlinkPoseSource:
    """The autopilot's own estimate, read from the MAVLink stream by the flight loop.

    ``local_position`` mode: LOCAL_POSITION_NED (#32, position and velocity
    NED) paired with the newest ATTITUDE_QUATERNION (#31, body FRD -> NED);
    a pose is emitted on each position message once an attitude is known.
    ``odometry`` mode: ODOMETRY (#331) with frame_id LOCAL_NED; its velocity
    is used when child_frame_id is LOCAL_NED, rotated into the world when it
    is BODY_FRD. Both carry the autopilot's body rates (rollspeed, pitchspeed, yawspeed:
    FRD, rad/s), passed on as the pose's ``omega_flu``.
    """

    name = "mavlink"
    #: the flight loop hands this source the autopilot's messages (``message_types``, ``feed``)
    feeds_on_link = True

    def __init__(self, mode: str = "local_position", gate: PoseGate | None = None):
        if mode not in ("local_position", "odometry"):
            raise InputError(f"mavlink pose mode must be local_position or odometry, not {mode!r}")
        self.mode = mode
        self.gate = gate
        self.clock = SourceClock(strict=False)  #: the autopilot's stamps of the accepted samples: order, resets
        self.latest: Pose | None = None
        self.stats = PoseStats()
        self._q_enu_flu: np.ndarray | None = None
        self._omega_flu: np.ndarray | None = None  #: body rates FLU of the newest ATTITUDE_QUATERNION (rad/s)
        self._fresh: Pose | None = None

    def message_types(self) -> tuple[str, ...]:
        """MAVLink message names this source listens to."""
        return ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION") if self.mode == "local_position" else ("ODOMETRY",)

    def feed(self, msg, t_recv: float) -> Pose | None:
        """Take one MAVLink message (pymavlink object) received at ``t_recv`` (monotonic s)."""
        kind = msg.get_type()
        if self.mode == "local_position":
            if kind == "ATTITUDE_QUATERNION":
                q_ned_frd = np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float)
                if not is_unit_quaternion(q_ned_frd):
                    self.stats.drop("bad attitude")
                    return None
                self._q_enu_flu = frames.q_ned_frd_to_enu_flu(q_ned_frd / np.linalg.norm(q_ned_frd))
                self._omega_flu = _rates_flu(msg)
                return None
            if kind != "LOCAL_POSITION_NED":
                return None
            if self._q_enu_flu is None:
                self.stats.drop("no attitude yet")
                return None
            p = frames.ned_to_enu(np.array([msg.x, msg.y, msg.z], dtype=float))
            v = frames.ned_to_enu(np.array([msg.vx, msg.vy, msg.vz], dtype=float))
            omega = None if self._omega_flu is None else self._omega_flu.copy()
            pose = Pose(t_recv, p, v, self._q_enu_flu.copy(), msg.time_boot_ms * 1e-3, True, omega)
        elif kind == "ODOMETRY":
            q_ned_frd = np.asarray(msg.q, dtype=float)
            if not is_unit_quaternion(q_ned_frd) or msg.frame_id not in (1, 20):  # MAV_FRAME_LOCAL_NED, LOCAL_FRD
                self.stats.drop("bad odometry")
                return None
            q = frames.q_ned_frd_to_enu_flu(q_ned_frd / np.linalg.norm(q_ned_frd))
            p = frames.ned_to_enu(np.array([msg.x, msg.y, msg.z], dtype=float))
            v_raw = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
            if msg.child_frame_id == 12:  # MAV_FRAME_BODY_FRD: body velocity, rotate into the world
                v = quat_to_rot(q) @ frames.frd_to_flu(v_raw)
            else:
                v = frames.ned_to_enu(v_raw)
            pose = Pose(t_recv, p, v, q, msg.time_usec * 1e-6, True, _rates_flu(msg))
        else:
            return None
        if not pose.is_finite():
            self.stats.drop("not finite")
            return None
        order = self.clock.check(pose.t_source, t_recv)  # older: a reordered sample, or the clock reset
        if order == "clock reset":  # the autopilot's clock went back for good (a reboot): its new clock from now
            if self.gate is not None:
                self.gate.reset_clock()
        elif order is not None:
            self.stats.drop(order)
            return None
        if self.gate is not None:
            reason = self.gate.check(t_recv, pose.t_source, pose.p)
            if reason is not None:
                self.stats.drop(reason)
                return None
            self.gate.accept(t_recv, pose.t_source, pose.p)
        self.clock.accept(pose.t_source)
        self.stats.received += 1
        self.latest = self._fresh = pose
        return pose

    def fileno(self) -> int | None:
        return None  # the flight loop owns the MAVLink socket

    def poll(self) -> Pose | None:
        fresh, self._fresh = self._fresh, None
        return fresh

    def close(self) -> None:
        pass
