"""Pose sources for ``gameflight fly``: where the controller's p, v, q come from.

Every source returns :class:`Pose` samples in the paper's frames (world ENU,
z up; body FLU; quaternion [w, x, y, z] body->world), stamped with the
``time.monotonic()`` instant the sample was taken off the wire. Conversions
from NED/FRD go through :mod:`gameflight.frames`, nowhere else.

Sources share one small interface (:class:`PoseSource`):

- ``fileno()``: a file descriptor that becomes readable when data arrives
  (the flight loop waits on it with ``select``), or ``None``;
- ``poll()``: read everything pending without blocking, return the newest
  :class:`Pose` or ``None`` if nothing new arrived;
- ``latest``: the newest pose so far; ``stats``: counters (received, dropped
  by reason);
- ``close()``.

The three kinds:

- :class:`MavlinkPoseSource` (``--pose mavlink``): fed by the flight loop with
  the autopilot's LOCAL_POSITION_NED + ATTITUDE_QUATERNION (a pose is formed
  when a position arrives and an attitude is known) or ODOMETRY.
- :class:`UdpPoseSource` (``--pose udp://HOST:PORT``): the compact packet of
  ``docs/pose-feed.md`` (:func:`pack_pose_packet`, :func:`parse_pose_packet`).
- :class:`MocapPoseSource` (``--pose mocap:TYPE://HOST``): the
  ``motioncapture`` package (vicon, optitrack, qualisys, vrpn, mock), read in a
  thread since its ``waitForNextFrame`` blocks (it releases the GIL).

When a sample carries no velocity, :class:`gameflight.core.estimation.SavitzkyGolayVelocity`
estimates it from the recent positions, as the paper's experiment did (section V.B),
the estimator the SITL sensor runs too.
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Protocol
from urllib.parse import urlparse

import numpy as np

from gameflight import frames
from gameflight.core.estimation import SavitzkyGolayVelocity
from gameflight.errors import InputError, LinkError

__all__ = [
    "Pose",
    "PoseSource",
    "PoseStats",
    "PoseGate",
    "MavlinkPoseSource",
    "UdpPoseSource",
    "MocapPoseSource",
    "PosePacket",
    "PacketError",
    "pack_pose_packet",
    "parse_pose_packet",
    "POSE_MAGIC",
    "POSE_VERSION",
    "FLAG_VELOCITY",
    "FLAG_NED",
    "make_pose_source",
    "parse_pose_spec",
]


@dataclass(frozen=True)
class Pose:
    """A pose in the paper's frames, stamped on arrival."""

    t: float  #: ``time.monotonic()`` when the sample was read (s)
    p: np.ndarray  #: position, world ENU, m, shape (3,)
    v: np.ndarray  #: velocity, world ENU, m/s, shape (3,) (measured or estimated)
    q: np.ndarray  #: attitude body FLU -> world ENU, [w, x, y, z], shape (4,)
    t_source: float | None = None  #: the sender's own timestamp (s), when it gives one
    velocity_measured: bool = False  #: False when v comes from the Savitzky-Golay estimate

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(self.p)) and np.all(np.isfinite(self.v)) and np.all(np.isfinite(self.q)))


@dataclass
class PoseStats:
    """Counters of a pose source."""

    received: int = 0  #: samples accepted
    dropped: dict[str, int] = field(default_factory=dict)  #: rejected samples, by reason

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


class PoseSource(Protocol):
    """What the flight loop needs of a pose source (see module docstring)."""

    latest: Pose | None
    stats: PoseStats
    #: human-readable name for logs and the dashboard
    name: str

    def fileno(self) -> int | None: ...

    def poll(self) -> Pose | None: ...

    def close(self) -> None: ...


# --------------------------------------------------------------------------- plausibility


class PoseGate:
    """Plausibility of a new pose against the last accepted one (udp and mavlink sources; docs/safety.md).

    Refused, with the reason counted as a drop:

    - ``clock jump``: the sender's clock advanced more than ``max_clock_lead_s``
      beyond ours since the last accepted pose. Without this, one packet
      stamped far in the future makes every later one "out of order" and
      blinds the source until the pose timeout ends the flight. A lead that
      persists for more than ``RESYNC_AFTER`` packets in a row is taken as a
      real gap (a stale burst read after a stall, a restarted sender) and the
      gate re-anchors on it (counted in ``resyncs``);
    - ``position jump``: farther from the last accepted position than
      ``max_speed_m_s * dt + slack_m`` (dt: arrival time since it), a pose no
      multicopter can have reached. The gate widens with dt, so after a real
      jump (a mocap re-labelling) poses are accepted again once it is
      physically possible, and the distance limit decides.

    Parameters
    ----------
    max_speed_m_s : float, m/s
    slack_m : float, m
    max_clock_lead_s : float, s
    """

    #: consecutive "clock jump" refusals after which the gate re-anchors on the sender's new clock
    RESYNC_AFTER = 3

    def __init__(self, max_speed_m_s: float = 20.0, slack_m: float = 0.5, max_clock_lead_s: float = 0.5):
        self.max_speed_m_s, self.slack_m, self.max_clock_lead_s = float(max_speed_m_s), float(slack_m), float(max_clock_lead_s)
        self._last: tuple[float, float | None, np.ndarray] | None = None
        self._clock_jumps = 0  #: consecutive refusals for a clock jump
        self._candidate: tuple | None = None  #: (clock offset, arrival, position, count) of the leading packets in a row
        self.resyncs = 0  #: times the gate re-anchored on a persistent clock lead

    @classmethod
    def from_config(cls, config) -> "PoseGate":
        return cls(config.pose_max_speed_m_s, config.pose_jump_slack_m, config.pose_max_clock_lead_s)

    def check(self, t_recv: float, t_source: float | None, p: np.ndarray) -> str | None:
        """The reason to refuse a pose (arrival ``t_recv`` s, sender time ``t_source`` s, position m), or None."""
        if self._last is None:
            return None
        t0, s0, p0 = self._last
        dt = max(0.0, t_recv - t0)
        if t_source is not None and s0 is not None and (t_source - s0) - dt > self.max_clock_lead_s:
            # One future-stamped packet is refused; a lead that persists is a real gap in the
            # stream (the flyer read a stale burst after a stall, the sender restarted its clock):
            # re-anchor, or every later pose would be refused until the pose timeout. "Persists"
            # means packets in a row that agree with each other (the same clock offset, positions
            # reachable from one another): stray packets with random stamps (a fuzzer, a spoofer)
            # never add up to a resync. The position is checked against the last accepted pose as always.
            offset = t_source - t_recv
            cand = self._candidate
            agrees = cand is not None and abs(offset - cand[0]) <= self.max_clock_lead_s and self._reachable(cand[1], cand[2], t_recv, p)
            n = cand[3] + 1 if agrees else 1
            self._candidate = (offset, t_recv, np.array(p, dtype=float), n)
            self._clock_jumps = n
            if n <= self.RESYNC_AFTER:
                return "clock jump"
            self.resyncs += 1
        self._candidate = None
        self._clock_jumps = 0
        if not self._reachable(t0, p0, t_recv, p):
            return "position jump"
        return None

    def _reachable(self, t_a: float, p_a: np.ndarray, t_b: float, p_b: np.ndarray) -> bool:
        """Whether p_b (at arrival t_b) is within max_speed * (t_b - t_a) + slack of p_a."""
        dt = max(0.0, t_b - t_a)
        return float(np.linalg.norm(np.asarray(p_b, dtype=float) - p_a)) <= self.max_speed_m_s * dt + self.slack_m

    def accept(self, t_recv: float, t_source: float | None, p: np.ndarray) -> None:
        self._last = (float(t_recv), t_source, np.array(p, dtype=float))


# --------------------------------------------------------------------------- mavlink


class MavlinkPoseSource:
    """The autopilot's own estimate, read from the MAVLink stream by the flight loop.

    ``local_position`` mode: LOCAL_POSITION_NED (#32, position and velocity
    NED) paired with the newest ATTITUDE_QUATERNION (#31, body FRD -> NED);
    a pose is emitted on each position message once an attitude is known.
    ``odometry`` mode: ODOMETRY (#331) with frame_id LOCAL_NED; its velocity
    is used when child_frame_id is LOCAL_NED, rotated into the world when it
    is BODY_FRD.
    """

    name = "mavlink"

    def __init__(self, mode: str = "local_position", gate: PoseGate | None = None):
        if mode not in ("local_position", "odometry"):
            raise InputError(f"mavlink pose mode must be local_position or odometry, not {mode!r}")
        self.mode = mode
        self.gate = gate
        self._last_source_t: float | None = None  #: the autopilot's stamp of the newest accepted sample (s)
        self.latest: Pose | None = None
        self.stats = PoseStats()
        self._q_enu_flu: np.ndarray | None = None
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
                if not _unit_quaternion(q_ned_frd):
                    self.stats.drop("bad attitude")
                    return None
                self._q_enu_flu = frames.q_ned_frd_to_enu_flu(q_ned_frd / np.linalg.norm(q_ned_frd))
                return None
            if kind != "LOCAL_POSITION_NED":
                return None
            if self._q_enu_flu is None:
                self.stats.drop("no attitude yet")
                return None
            p = frames.ned_to_enu(np.array([msg.x, msg.y, msg.z], dtype=float))
            v = frames.ned_to_enu(np.array([msg.vx, msg.vy, msg.vz], dtype=float))
            pose = Pose(t_recv, p, v, self._q_enu_flu.copy(), msg.time_boot_ms * 1e-3, True)
        elif kind == "ODOMETRY":
            q_ned_frd = np.asarray(msg.q, dtype=float)
            if not _unit_quaternion(q_ned_frd) or msg.frame_id not in (1, 20):  # MAV_FRAME_LOCAL_NED, LOCAL_FRD
                self.stats.drop("bad odometry")
                return None
            q = frames.q_ned_frd_to_enu_flu(q_ned_frd / np.linalg.norm(q_ned_frd))
            p = frames.ned_to_enu(np.array([msg.x, msg.y, msg.z], dtype=float))
            v_raw = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
            if msg.child_frame_id == 12:  # MAV_FRAME_BODY_FRD: body velocity, rotate into the world
                from gameflight.core.quat import quat_to_rot

                v = quat_to_rot(q) @ frames.frd_to_flu(v_raw)
            else:
                v = frames.ned_to_enu(v_raw)
            pose = Pose(t_recv, p, v, q, msg.time_usec * 1e-6, True)
        else:
            return None
        if not pose.is_finite():
            self.stats.drop("not finite")
            return None
        if self._last_source_t is not None and pose.t_source < self._last_source_t:
            self.stats.drop("out of order")  # a reordered (older) sample: the newer one is already in use
            return None
        if self.gate is not None:
            reason = self.gate.check(t_recv, pose.t_source, pose.p)
            if reason is not None:
                self.stats.drop(reason)
                return None
            self.gate.accept(t_recv, pose.t_source, pose.p)
        self._last_source_t = pose.t_source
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


def _unit_quaternion(q: np.ndarray) -> bool:
    n = float(np.linalg.norm(q)) if np.all(np.isfinite(q)) else math.nan
    return math.isfinite(n) and abs(n - 1.0) < 0.1


# --------------------------------------------------------------------------- udp packet

#: first two bytes of every pose packet
POSE_MAGIC = b"GF"
#: packet format version this code reads and writes
POSE_VERSION = 1
#: flags bit 0: the packet carries a velocity (and is 56 bytes long)
FLAG_VELOCITY = 0x01
#: flags bit 1: position/velocity in NED and attitude body FRD -> NED (else ENU and FLU -> ENU)
FLAG_NED = 0x02

_HEAD = struct.Struct("<2sBBIQ3f4f")  # magic, version, flags, seq, time_usec, p[3], q[4]: 44 bytes
_VEL = struct.Struct("<3f")  # v[3]: 12 bytes
PACKET_SIZE = _HEAD.size
PACKET_SIZE_VELOCITY = _HEAD.size + _VEL.size


class PacketError(ValueError):
    """A pose packet that cannot be used; ``reason`` is a short key used to count drops."""

    def __init__(self, reason: str, detail: str):
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


@dataclass(frozen=True)
class PosePacket:
    """A decoded pose packet, in the frame its flags declare (see docs/pose-feed.md)."""

    seq: int  #: sender's counter (uint32, wraps)
    time_usec: int  #: sender's timestamp, microseconds, any epoch, monotonic
    p: np.ndarray  #: position, m, shape (3,)
    q: np.ndarray  #: attitude [w, x, y, z] body -> world, shape (4,)
    v: np.ndarray | None  #: velocity, m/s, shape (3,), or None
    ned: bool  #: True: NED world and FRD body; False: ENU world and FLU body

    def to_paper(self) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """(p_enu, v_enu or None, q_enu_flu) of this packet, converted with :mod:`gameflight.frames`."""
        q = self.q / np.linalg.norm(self.q)
        if not self.ned:
            return self.p.astype(float), None if self.v is None else self.v.astype(float), q
        v = None if self.v is None else frames.ned_to_enu(self.v.astype(float))
        return frames.ned_to_enu(self.p.astype(float)), v, frames.q_ned_frd_to_enu_flu(q)


def pack_pose_packet(
    seq: int,
    time_usec: int,
    p,
    q,
    v=None,
    ned: bool = False,
) -> bytes:
    """Encode one pose packet (little-endian, 44 bytes, or 56 with a velocity; docs/pose-feed.md)."""
    flags = (FLAG_VELOCITY if v is not None else 0) | (FLAG_NED if ned else 0)
    head = _HEAD.pack(POSE_MAGIC, POSE_VERSION, flags, seq & 0xFFFFFFFF, int(time_usec), *map(float, p), *map(float, q))
    return head + (_VEL.pack(*map(float, v)) if v is not None else b"")


def parse_pose_packet(data: bytes) -> PosePacket:
    """Decode and validate one pose packet.

    Raises
    ------
    PacketError
        ``length`` (not 44/56 bytes, or not matching the velocity flag),
        ``magic``, ``version``, ``flags`` (unknown bits), ``not finite`` (NaN or
        Inf anywhere), ``quaternion`` (norm not within 0.9..1.1).
    """
    if len(data) not in (PACKET_SIZE, PACKET_SIZE_VELOCITY):
        raise PacketError("length", f"{len(data)} bytes, expected {PACKET_SIZE} or {PACKET_SIZE_VELOCITY}")
    magic, version, flags, seq, time_usec, *rest = _HEAD.unpack_from(data)
    if magic != POSE_MAGIC:
        raise PacketError("magic", f"{magic!r}, expected {POSE_MAGIC!r}")
    if version != POSE_VERSION:
        raise PacketError("version", f"{version}, this reader knows {POSE_VERSION}")
    if flags & ~(FLAG_VELOCITY | FLAG_NED):
        raise PacketError("flags", f"unknown flag bits 0x{flags:02x}")
    has_v = bool(flags & FLAG_VELOCITY)
    if len(data) != (PACKET_SIZE_VELOCITY if has_v else PACKET_SIZE):
        raise PacketError("length", f"{len(data)} bytes does not match the velocity flag ({has_v})")
    p = np.array(rest[0:3], dtype=float)
    q = np.array(rest[3:7], dtype=float)
    v = np.array(_VEL.unpack_from(data, PACKET_SIZE), dtype=float) if has_v else None
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and (v is None or np.all(np.isfinite(v)))):
        raise PacketError("not finite", "NaN or Inf in position, attitude or velocity")
    if not _unit_quaternion(q):
        raise PacketError("quaternion", f"norm {np.linalg.norm(q):.3f} is not 1")
    return PosePacket(seq, time_usec, p, q, v, bool(flags & FLAG_NED))


class UdpPoseSource:
    """Pose packets (docs/pose-feed.md) received on a UDP socket bound to HOST:PORT.

    Packets that fail :func:`parse_pose_packet` or come out of order (a
    sender timestamp not newer than the last accepted one) are dropped and
    counted by reason in ``stats``. Without a velocity in the packet, the
    velocity is the Savitzky-Golay estimate over the sender's timestamps.
    """

    def __init__(self, host: str, port: int, window: int = 9, polyorder: int = 2, gate: PoseGate | None = None):
        self.name = f"udp://{host}:{port}"
        self.gate = gate
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"cannot listen for poses on {host}:{port}: {exc}") from exc
        self.sock.setblocking(False)
        self.latest: Pose | None = None
        self.stats = PoseStats()
        self._filter = SavitzkyGolayVelocity(window, polyorder)
        self._last_usec: int | None = None

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def fileno(self) -> int | None:
        return self.sock.fileno()

    def poll(self) -> Pose | None:
        fresh = None
        while True:
            try:
                data = self.sock.recv(2048)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            t_recv = time.monotonic()
            pose = self.accept(data, t_recv)
            if pose is not None:
                fresh = pose
        return fresh

    def accept(self, data: bytes, t_recv: float) -> Pose | None:
        """Validate one datagram received at ``t_recv``; return the pose or None (counted as a drop)."""
        try:
            pkt = parse_pose_packet(data)
        except PacketError as exc:
            self.stats.drop(exc.reason)
            return None
        if self._last_usec is not None and pkt.time_usec <= self._last_usec:
            self.stats.drop("out of order")
            return None
        p, v, q = pkt.to_paper()
        t_src = pkt.time_usec * 1e-6
        if self.gate is not None:
            reason = self.gate.check(t_recv, t_src, p)
            if reason is not None:
                self.stats.drop(reason)
                return None
            self.gate.accept(t_recv, t_src, p)
        self._last_usec = pkt.time_usec
        measured = v is not None
        if v is None:
            v = self._filter.update(t_src, p)
        pose = Pose(t_recv, p, v, q, t_src, measured)
        self.stats.received += 1
        self.latest = pose
        return pose

    def close(self) -> None:
        self.sock.close()


# --------------------------------------------------------------------------- mocap


class MocapPoseSource:
    """A motion-capture system through the ``motioncapture`` package.

    ``motioncapture.connect(kind, cfg)`` with ``cfg = {"hostname": host}``
    (``mock`` takes its own keys, e.g. ``rigid_bodies`` and ``frequency``).
    A reader thread waits for frames and stamps them on arrival (the package
    exposes no timestamps); a socket pair wakes the flight loop. The mocap
    world is taken as ENU with bodies FLU (``frame="enu"``, the usual z-up
    set-up) or as NED/FRD (``frame="ned"``). Velocity: Savitzky-Golay over
    the arrival stamps.
    """

    KINDS = ("vicon", "optitrack", "optitrack_closed_source", "qualisys", "vrpn", "motionanalysis", "nokov", "fzmotion", "mock")

    def __init__(
        self,
        kind: str,
        cfg: dict[str, str],
        rigid_body: str | None = None,
        frame: str = "enu",
        window: int = 9,
        polyorder: int = 2,
        connect_timeout_s: float = 5.0,
    ):
        if kind not in self.KINDS:
            raise InputError(f"mocap type {kind!r} is not one of {', '.join(self.KINDS)}")
        if frame not in ("enu", "ned"):
            raise InputError(f"mocap frame must be enu or ned, not {frame!r}")
        self.name = f"mocap:{kind}"
        self.kind, self.frame, self.rigid_body = kind, frame, rigid_body
        self.latest: Pose | None = None
        self.stats = PoseStats()
        self._filter = SavitzkyGolayVelocity(window, polyorder)
        self._lock = threading.Lock()
        self._pending: Pose | None = None
        self._stop = threading.Event()
        self._error: str | None = None
        self._rx, self._tx = socket.socketpair()
        self._rx.setblocking(False)
        self._tx.setblocking(False)
        import motioncapture  # lazily: a compiled extension

        try:
            self._mc = motioncapture.connect(kind, {k: str(v) for k, v in cfg.items()})
        except Exception as exc:  # the binding raises RuntimeError with the SDK's message
            self._rx.close()
            self._tx.close()
            raise LinkError(f"cannot connect to the {kind} motion-capture system: {exc}") from exc
        self._thread = threading.Thread(target=self._run, name=f"mocap-{kind}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._mc.waitForNextFrame()
                bodies = self._mc.rigidBodies
            except Exception as exc:  # pragma: no cover - depends on the SDK
                self._error = str(exc)
                break
            t_recv = time.monotonic()
            body = self._pick(bodies)
            if body is None:
                with self._lock:
                    self.stats.drop("rigid body not seen")
                continue
            rot = body.rotation
            p = np.array(body.position, dtype=float)
            q = np.array([rot.w, rot.x, rot.y, rot.z], dtype=float)
            if not (np.all(np.isfinite(p)) and _unit_quaternion(q)):
                with self._lock:
                    self.stats.drop("not finite")  # an occluded body is reported as NaN by some SDKs
                continue
            q = q / np.linalg.norm(q)
            if self.frame == "ned":
                p, q = frames.ned_to_enu(p), frames.q_ned_frd_to_enu_flu(q)
            with self._lock:
                v = self._filter.update(t_recv, p)
                pose = Pose(t_recv, p, v, q, None, False)
                self._pending = pose
                self.stats.received += 1
            try:
                self._tx.send(b"\x01")
            except OSError:
                pass

    def _pick(self, bodies):
        if self.rigid_body is not None:
            return bodies.get(self.rigid_body)
        if not bodies:
            return None
        return bodies[sorted(bodies)[0]]

    def fileno(self) -> int | None:
        return self._rx.fileno()

    def poll(self) -> Pose | None:
        try:
            while self._rx.recv(4096):
                pass
        except (BlockingIOError, InterruptedError, OSError):
            pass
        if self._error is not None:
            raise LinkError(f"motion-capture stream failed: {self._error}")
        with self._lock:
            fresh, self._pending = self._pending, None
        if fresh is not None:
            self.latest = fresh
        return fresh

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self._rx.close()
        self._tx.close()


# --------------------------------------------------------------------------- factory


def parse_pose_spec(spec: str) -> tuple[str, dict]:
    """Check a ``--pose`` text and split it: ``("mavlink", {})``, ``("udp", {host, port})`` or
    ``("mocap", {kind, cfg, rigid_body})``; :class:`InputError` when it is none of them."""
    if spec == "mavlink":
        return "mavlink", {}
    if spec.startswith("udp://"):
        try:
            url = urlparse(spec)
            host, port = url.hostname, url.port
        except ValueError:
            host = port = None
        if not host or not port:
            raise InputError(f"pose source {spec!r}: expected udp://HOST:PORT")
        return "udp", {"host": host, "port": port}
    if spec.startswith("mocap:"):
        kind, sep, tail = spec[len("mocap:") :].partition("://")
        if not sep or not kind:
            raise InputError(f"pose source {spec!r}: expected mocap:TYPE://HOST")
        if kind not in MocapPoseSource.KINDS:
            raise InputError(f"pose source {spec!r}: mocap type {kind!r} is not one of {', '.join(MocapPoseSource.KINDS)}")
        host, _, query = tail.partition("?")
        cfg: dict[str, str] = {"hostname": host} if host else {}
        rigid_body = None
        for item in filter(None, query.split("&")):
            key, _, value = item.partition("=")
            if key == "rigid_body":
                rigid_body = value
            else:
                cfg[key] = value
        return "mocap", {"kind": kind, "cfg": cfg, "rigid_body": rigid_body}
    raise InputError(f"unknown pose source {spec!r}: use mavlink, udp://HOST:PORT or mocap:TYPE://HOST")


def make_pose_source(spec: str, config=None, mavlink_mode: str = "local_position"):
    """Build a pose source from its ``--pose`` text (:func:`parse_pose_spec`).

    ``mocap:mock://?rigid_bodies=cf1(0,0,0.5,1,0,0,0)&frequency=100``: query
    keys become the connection's config; ``rigid_body=NAME`` picks a body
    (else ``config.rigid_body``). ``config`` is a
    :class:`gameflight.config.fly.FlyConfig` (filter window, rigid body,
    mocap frame).
    """
    window = config.velocity_filter.window if config is not None else 9
    polyorder = config.velocity_filter.polyorder if config is not None else 2
    kind, args = parse_pose_spec(spec)
    gate = PoseGate.from_config(config) if config is not None else None
    if kind == "mavlink":
        return MavlinkPoseSource(mavlink_mode, gate)
    if kind == "udp":
        return UdpPoseSource(args["host"], args["port"], window, polyorder, gate)
    rigid_body = args["rigid_body"] or (config.rigid_body if config is not None else None)
    frame = config.mocap_frame if config is not None else "enu"
    return MocapPoseSource(args["kind"], args["cfg"], rigid_body, frame, window, polyorder)
