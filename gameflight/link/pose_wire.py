"""The UDP pose packet of ``gameflight fly --pose udp://HOST:PORT`` (docs/pose-feed.md): encoding and validation.

One pose per datagram, little-endian, no padding: ``<2sBBIQ3f4f`` (44 bytes),
then ``<3f`` (12 bytes) when the velocity flag is set. The frame is the one the
flags declare (ENU world and FLU body, or NED and FRD); :meth:`PosePacket.to_paper`
converts to the paper's frames through :mod:`gameflight.frames`. The socket
that receives these packets is :class:`gameflight.pose.udp.UdpPoseSource`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from gameflight import frames

__all__ = [
    "POSE_MAGIC",
    "POSE_VERSION",
    "FLAG_VELOCITY",
    "FLAG_NED",
    "PACKET_SIZE",
    "PACKET_SIZE_VELOCITY",
    "PacketError",
    "PosePacket",
    "pack_pose_packet",
    "parse_pose_packet",
    "is_unit_quaternion",
]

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
#: bytes of a packet without a velocity
PACKET_SIZE = _HEAD.size
#: bytes of a packet with a velocity
PACKET_SIZE_VELOCITY = _HEAD.size + _VEL.size


def is_unit_quaternion(q: np.ndarray) -> bool:
    """Whether a quaternion read off a wire is usable: finite, norm within 1 +- 0.1 (it is then normalised)."""
    n = float(np.linalg.norm(q)) if np.all(np.isfinite(q)) else math.nan
    return math.isfinite(n) and abs(n - 1.0) < 0.1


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
    if not is_unit_quaternion(q):
        raise PacketError("quaternion", f"norm {np.linalg.norm(q):.3f} is not 1")
    return PosePacket(seq, time_usec, p, q, v, bool(flags & FLAG_NED))
