"""Mutation-based fuzzing of the wire: MAVLink 2 frames and gameflight pose packets (test support).

Used by the fault tests (tests/test_faults_*.py) and the fault campaign
(benchmarks/fault_campaign.py, through :mod:`support.campaign`); it is not
part of the gameflight package.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from gameflight.link.connection import mavlink_module
from gameflight.link.pose_wire import pack_pose_packet
from gameflight.link.relay import split_mavlink_frames

__all__ = ["WireFuzzer", "MAVLINK_MUTATIONS", "POSE_MUTATIONS"]

_V2_START = 0xFD  #: MAVLink 2 start byte

#: values a fuzzed float field takes (besides random ones): NaN, infinities, huge, tiny, zero
_SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e-38, 0.0, -0.0)
_INT_RANGES = {
    "uint8_t": (0, 255),
    "int8_t": (-128, 127),
    "uint16_t": (0, 65535),
    "int16_t": (-32768, 32767),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}
#: mutation kinds of :class:`WireFuzzer` and their weights
MAVLINK_MUTATIONS = {"fields": 0.3, "msgid": 0.1, "truncate": 0.15, "bitflip": 0.15, "crc": 0.1, "random": 0.2}
POSE_MUTATIONS = {"fields": 0.3, "truncate": 0.15, "bitflip": 0.25, "random": 0.15, "header": 0.15}


class WireFuzzer:
    """Mutation-based fuzzing of MAVLink 2 frames and gameflight pose packets (docs/pose-feed.md).

    MAVLink mutations of a real frame (seen on the wire) or of a new message:

    - ``fields``: decoded with pymavlink, 1 to 3 fields set to NaN, +-Inf, +-3.4e38,
      tiny, zero or a random value of the field's type (ids and targets too),
      re-encoded: a *valid* frame (correct CRC) carrying bad values;
    - ``msgid``: the header's message id replaced by another known id, the CRC
      recomputed with that id's CRC_EXTRA: a valid frame read as the wrong message;
    - ``truncate``: cut at a random length; ``bitflip``: 1 to 4 bits flipped;
      ``crc``: the checksum corrupted; ``random``: 1 to 280 random bytes.

    Pose packet mutations: ``fields`` (a well-formed packet with NaN, Inf, huge,
    non-unit quaternion, zero or far-future/past timestamps), ``header`` (bad
    magic, version or flags), ``truncate``, ``bitflip``, ``random``.

    Parameters
    ----------
    rng : numpy.random.Generator
    mavlink_mutations : weights of the MAVLink mutation kinds (default :data:`MAVLINK_MUTATIONS`)
    pose_mutations : weights of the pose mutation kinds (default :data:`POSE_MUTATIONS`)
    """

    def __init__(
        self,
        rng: np.random.Generator,
        mavlink_mutations: dict[str, float] | None = None,
        pose_mutations: dict[str, float] | None = None,
    ):
        self.rng = rng
        self.mavlink_mutations = dict(mavlink_mutations or MAVLINK_MUTATIONS)
        self.pose_mutations = dict(pose_mutations or POSE_MUTATIONS)
        self.mavlink = mavlink_module().mavlink
        self._parser = self.mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._ids = sorted(self.mavlink.mavlink_map)
        self.counts: dict[str, int] = {}

    def _pick(self, weights: dict[str, float]) -> str:
        names = list(weights)
        p = np.array([weights[n] for n in names])
        kind = names[int(self.rng.choice(len(names), p=p / p.sum()))]
        self.counts[kind] = self.counts.get(kind, 0) + 1
        return kind

    def _value(self, ftype: str, old):
        r = self.rng
        if ftype in ("float", "double"):
            return (
                float(_SPECIAL_FLOATS[int(r.integers(len(_SPECIAL_FLOATS)))])
                if r.random() < 0.7
                else float(r.normal(0.0, 1e3))
            )
        if ftype in _INT_RANGES:
            lo, hi = _INT_RANGES[ftype]
            return int(r.integers(lo, hi, endpoint=True, dtype=np.uint64 if lo == 0 and hi > 2**62 else np.int64))
        if ftype == "char":
            return bytes(r.integers(0, 256, int(r.integers(0, 17)), dtype=np.uint8))
        return old

    def _mutate_fields(self, msg) -> bytes | None:
        names = [n for n in msg.fieldnames]
        for _ in range(int(self.rng.integers(1, 4))):
            i = int(self.rng.integers(len(names)))
            name, ftype = names[i], msg.fieldtypes[i]
            old = getattr(msg, name)
            if isinstance(old, list):
                old = list(old)
                j = int(self.rng.integers(len(old)))
                old[j] = self._value(ftype, old[j])
                setattr(msg, name, old)
            else:
                setattr(msg, name, self._value(ftype, old))
        src_sys = msg.get_srcSystem() if self.rng.random() < 0.8 else int(self.rng.integers(0, 256))
        mav = self.mavlink.MAVLink(None, srcSystem=src_sys, srcComponent=msg.get_srcComponent())
        mav.seq = int(self.rng.integers(0, 256))
        try:
            return bytes(msg.pack(mav))
        except Exception:  # a value pymavlink cannot pack (struct range): fall back to random bytes
            return None

    def _recrc(self, frame: bytearray) -> bytes:
        """Recompute a MAVLink 2 frame's CRC for the message id in its header."""
        msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        n = frame[1]
        crc = self.mavlink.x25crc(bytes(frame[1 : 10 + n]))
        crc.accumulate(struct.pack("B", self.mavlink.mavlink_map[msg_id].crc_extra))
        frame[10 + n : 12 + n] = struct.pack("<H", crc.crc)
        return bytes(frame)

    def mavlink_frame(self, seed: bytes | None) -> tuple[str, bytes]:
        """(mutation kind, bytes) of one fuzzed datagram; ``seed`` is a real MAVLink 2 frame or None."""
        r = self.rng
        kind = self._pick(self.mavlink_mutations)
        frames = split_mavlink_frames(seed) if seed else []
        frame = (
            bytearray(frames[0][1]) if frames and frames[0][0] is not None and frames[0][1][0] == _V2_START else None
        )
        if kind == "random" or frame is None:
            return kind, bytes(r.integers(0, 256, int(r.integers(1, 281)), dtype=np.uint8))
        if kind == "fields":
            msgs = self._parser.parse_buffer(bytes(frame)) or []
            if msgs and msgs[0].get_type() != "BAD_DATA":
                out = self._mutate_fields(msgs[0])
                if out is not None:
                    return kind, out
            return kind, bytes(r.integers(0, 256, int(r.integers(1, 281)), dtype=np.uint8))
        if kind == "msgid":
            new_id = self._ids[int(r.integers(len(self._ids)))]
            frame[7:10] = bytes((new_id & 0xFF, (new_id >> 8) & 0xFF, (new_id >> 16) & 0xFF))
            frame[2] &= 0xFE  # no signature: the frame ends at the CRC
            return kind, self._recrc(frame[: 12 + frame[1]])
        if kind == "truncate":
            return kind, bytes(frame[: int(r.integers(0, len(frame)))])
        if kind == "bitflip":  # distinct bits: two flips of one bit would give back the valid frame (a replay)
            for bit in r.choice(len(frame) * 8, size=min(len(frame) * 8, int(r.integers(1, 5))), replace=False):
                frame[int(bit) // 8] ^= 1 << (int(bit) % 8)
            return kind, bytes(frame)
        n = frame[1]  # crc
        frame[10 + n] ^= int(r.integers(1, 256))
        return kind, bytes(frame)

    def pose_packet(self, seed: bytes) -> tuple[str, bytes]:
        """(mutation kind, bytes) of one fuzzed pose datagram, from a real packet ``seed``."""
        r = self.rng
        kind = self._pick(self.pose_mutations)
        data = bytearray(seed)
        if kind == "random":
            return kind, bytes(r.integers(0, 256, int(r.integers(1, 80)), dtype=np.uint8))
        if kind == "truncate":
            return kind, bytes(data[: int(r.integers(0, len(data)))])
        if kind == "bitflip":
            for bit in r.choice(len(data) * 8, size=min(len(data) * 8, int(r.integers(1, 5))), replace=False):
                data[int(bit) // 8] ^= 1 << (int(bit) % 8)
            return kind, bytes(data)
        if kind == "header":
            which = int(r.integers(3))
            data[which if which < 2 else 2 + int(r.integers(2))] ^= int(r.integers(1, 256))
            return kind, bytes(data)
        # fields: a well-formed packet with bad values
        seq, t_usec = struct.unpack_from("<IQ", seed, 4)
        p = list(struct.unpack_from("<3f", seed, 16))
        q = list(struct.unpack_from("<4f", seed, 28))
        v = list(struct.unpack_from("<3f", seed, 44)) if len(seed) >= 56 else None
        what = int(r.integers(5))
        if what == 0:
            p[int(r.integers(3))] = float(_SPECIAL_FLOATS[int(r.integers(len(_SPECIAL_FLOATS)))])
        elif what == 1:
            q = [float(x) for x in r.normal(0.0, 1.0, 4) * (r.random() * 3)]
        elif what == 2:
            t_usec = int(r.integers(0, 2**63))  # far future or past
        elif what == 3 and v is not None:
            v[int(r.integers(3))] = float(_SPECIAL_FLOATS[int(r.integers(len(_SPECIAL_FLOATS)))])
        else:
            p = [float(x) for x in r.normal(0.0, 1e4, 3)]  # finite but far away
        flags_ned = bool(seed[3] & 0x02)
        try:
            return kind, pack_pose_packet(seq, t_usec, p, q, v, ned=flags_ned)
        except (struct.error, OverflowError):
            return kind, bytes(data)
