"""A lossy UDP relay: link faults between ``gameflight fly`` and an autopilot, on purpose.

``gameflight relay --listen udpin:HOST:P --forward udpout:HOST:Q`` listens on
P (where the autopilot, or the simulated vehicle, sends) and forwards every
datagram to Q (where the flyer listens); whatever comes back from Q is sent
to the last peer seen on P. Both directions pass through the same faults,
drawn from one seeded :class:`numpy.random.Generator`:

- ``loss``: each datagram is dropped with this probability;
- ``duplicate``: a datagram that survives is sent twice with this probability;
- ``reorder``: a datagram is held back with this probability and sent right
  after the next datagram of the same direction (or after 50 ms if none
  comes), so the two arrive swapped;
- ``delay_ms`` + ``jitter_ms``: each datagram leaves ``delay_ms + U(0, jitter_ms)``
  after it arrived (a jitter larger than the gap between datagrams reorders
  them too);
- blackout windows (``--blackout START:DURATION[:DIRECTION[:IDS]]``): from
  START s after the first datagram, for DURATION s, drop the datagrams of a
  direction (``forward``: from the listen side to the forward side; ``back``:
  the other way; ``both``) or, with IDS (comma-separated MAVLink message
  ids), only those MAVLink frames (e.g. ``0`` for HEARTBEAT,
  ``32,31`` for LOCAL_POSITION_NED and ATTITUDE_QUATERNION), leaving the
  rest of the datagram.

Nothing here decodes MAVLink beyond the frame header (start byte, length,
message id) needed to cut frames out of a datagram; CRCs and signatures
pass untouched. Counters per direction are in :class:`RelayStats`.
"""

from __future__ import annotations

import heapq
import json
import math
import select
import signal
import socket
import struct
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Callable, Literal, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from gameflight.errors import InputError, LinkError

__all__ = ["WireFuzzer", "Blackout", "RelayOptions", "DirectionStats", "RelayStats", "LossyRelay", "parse_blackout", "split_mavlink_frames", "relay_command"]

#: a held-back (reordered) datagram leaves at the latest this long after it arrived (s)
REORDER_MAX_HOLD_S = 0.05
_V2_START, _V1_START = 0xFD, 0xFE


class Blackout(BaseModel):
    """A window in which a direction (or some MAVLink message ids of it) is dropped."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    start_s: float = Field(..., ge=0.0, allow_inf_nan=False)  #: s after the first datagram
    duration_s: float = Field(..., gt=0.0, allow_inf_nan=False)  #: s
    direction: Literal["forward", "back", "both"] = "both"
    msg_ids: Optional[tuple[int, ...]] = None  #: only these MAVLink message ids; None: whole datagrams

    def active(self, t: float, direction: str) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s and self.direction in (direction, "both")


class RelayOptions(BaseModel):
    """The faults of a relay (probabilities per datagram, times in ms or s as named)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    loss: float = Field(0.0, ge=0.0, le=1.0)
    duplicate: float = Field(0.0, ge=0.0, le=1.0)
    reorder: float = Field(0.0, ge=0.0, le=1.0)
    delay_ms: float = Field(0.0, ge=0.0, le=10_000.0)
    jitter_ms: float = Field(0.0, ge=0.0, le=10_000.0)
    blackouts: tuple[Blackout, ...] = ()
    #: time origin of the blackouts: the first datagram, or the first PX4 HEARTBEAT that reports OFFBOARD
    origin: Literal["first", "offboard"] = "first"


def parse_blackout(text: str) -> Blackout:
    """``START:DURATION[:DIRECTION[:IDS]]`` (s, s, forward|back|both, ids comma-separated) -> :class:`Blackout`."""
    parts = str(text).split(":")
    if not 2 <= len(parts) <= 4:
        raise InputError(f"--blackout {text!r}: expected START:DURATION[:DIRECTION[:IDS]], e.g. 8:0.5 or 8:4:forward:0")
    try:
        start, duration = float(parts[0]), float(parts[1])
        ids = tuple(int(x) for x in parts[3].split(",") if x != "") if len(parts) == 4 else None
    except ValueError:
        raise InputError(f"--blackout {text!r}: START and DURATION are seconds, IDS integers") from None
    try:
        return Blackout(start_s=start, duration_s=duration, direction=parts[2] if len(parts) >= 3 else "both", msg_ids=ids or None)
    except ValidationError as exc:
        raise InputError(f"--blackout {text!r}: {exc.errors(include_url=False)[0]['msg']}") from None


def split_mavlink_frames(data: bytes) -> list[tuple[int | None, bytes]]:
    """Cut a datagram into (message id, frame bytes) by the MAVLink 1/2 headers.

    MAVLink 2: ``0xFD len incompat compat seq sys comp id(3, LE) payload crc(2) [signature(13)]``;
    MAVLink 1: ``0xFE len seq sys comp id payload crc(2)``. Bytes that do not
    start a frame (or a frame cut short) come back as one piece with id None.
    """
    out: list[tuple[int | None, bytes]] = []
    i, n = 0, len(data)
    while i < n:
        start = data[i]
        if start == _V2_START and i + 10 <= n:
            size = 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)
            msg_id = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
        elif start == _V1_START and i + 6 <= n:
            size = 8 + data[i + 1]
            msg_id = data[i + 5]
        else:
            out.append((None, data[i:]))
            break
        if i + size > n:
            out.append((None, data[i:]))
            break
        out.append((msg_id, data[i : i + size]))
        i += size
    return out


def _reports_offboard(data: bytes) -> bool:
    """Whether a datagram holds a PX4 HEARTBEAT (autopilot 12) whose custom mode's main mode is OFFBOARD (6)."""
    for msg_id, frame in split_mavlink_frames(data):
        if msg_id == 0 and frame[0] == _V2_START and frame[1] >= 6:
            custom_mode, autopilot = struct.unpack_from("<I", frame, 10)[0], frame[15]
            if autopilot == 12 and (custom_mode >> 16) & 0xFF == 6:
                return True
    return False


@dataclass
class DirectionStats:
    """Counters of one direction of the relay (datagrams)."""

    received: int = 0
    forwarded: int = 0  #: datagrams sent on (duplicates included)
    lost: int = 0  #: dropped by ``loss``
    duplicated: int = 0  #: extra copies sent
    reordered: int = 0  #: held back behind the next datagram
    blacked_out: int = 0  #: dropped whole by a blackout window
    frames_cut: int = 0  #: MAVLink frames removed by an id blackout
    no_peer: int = 0  #: nothing to send back to yet (no datagram seen on the listen side)
    injected: int = 0  #: datagrams injected (a fuzzer's), not counted in forwarded


@dataclass
class RelayStats:
    forward: DirectionStats = field(default_factory=DirectionStats)  #: from the listen side to the forward side
    back: DirectionStats = field(default_factory=DirectionStats)  #: from the forward side to the listen side
    first_datagram_s: float | None = None  #: clock time of the first datagram
    origin_s: float | None = None  #: clock time of the blackouts' origin (first datagram, or first OFFBOARD heartbeat)
    origin_wall_s: float | None = None  #: the same instant on the wall clock (time.time(), as a tlog stamps)

    def as_dict(self) -> dict:
        return {"forward": asdict(self.forward), "back": asdict(self.back), "origin_wall_s": self.origin_wall_s}


class LossyRelay:
    """The relay itself: two UDP sockets and a delivery queue (see the module docstring).

    Parameters
    ----------
    listen : (host, port) to bind; the peer that sends here gets the replies
    forward : (host, port) to send to
    options : RelayOptions
    rng : numpy.random.Generator (seeded by the caller)
    clock : monotonic clock (s)
    """

    def __init__(self, listen: tuple[str, int], forward: tuple[str, int], options: RelayOptions, rng: np.random.Generator, clock: Callable[[], float] = time.monotonic):
        self.options, self.rng, self.clock = options, rng, clock
        self.forward_addr = (forward[0], int(forward[1]))
        self.listen_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.forward_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.listen_sock.bind((listen[0], int(listen[1])))
            self.forward_sock.bind((listen[0] if listen[0] not in ("0.0.0.0", "") else "127.0.0.1", 0))
        except OSError as exc:
            self.close()
            raise LinkError(f"relay cannot listen on {listen[0]}:{listen[1]}: {exc}") from exc
        for s in (self.listen_sock, self.forward_sock):
            s.setblocking(False)
        self.peer: tuple[str, int] | None = None  #: the listen side's address (last seen)
        self.stats = RelayStats()
        #: callables ``(direction, data, now)`` shown every datagram as it arrives, before any fault
        self.observers: list[Callable[[str, bytes, float], None]] = []
        self._queue: list[tuple[float, int, str, bytes]] = []  # (release time, order, direction, data)
        self._order = 0
        self._held: dict[str, tuple[float, bytes] | None] = {"forward": None, "back": None}

    @property
    def listen_address(self) -> tuple[str, int]:
        return self.listen_sock.getsockname()

    # ------------------------------------------------------------------ faults
    def _elapsed(self, now: float, data: bytes) -> float | None:
        """Seconds since the blackouts' origin (None before it)."""
        st = self.stats
        if st.first_datagram_s is None:
            st.first_datagram_s = now
        if st.origin_s is None and (self.options.origin == "first" or _reports_offboard(data)):
            st.origin_s, st.origin_wall_s = now, time.time()
        return None if st.origin_s is None else now - st.origin_s

    def _schedule(self, release: float, direction: str, data: bytes) -> None:
        heapq.heappush(self._queue, (release, self._order, direction, data))
        self._order += 1

    def ingest(self, direction: str, data: bytes, now: float) -> None:
        """One datagram arrived (``forward``: on the listen socket; ``back``: on the forward socket)."""
        o, st = self.options, getattr(self.stats, direction)
        st.received += 1
        for observer in self.observers:
            observer(direction, data, now)
        t = self._elapsed(now, data)
        for window in o.blackouts:
            if t is None or not window.active(t, direction):
                continue
            if window.msg_ids is None:
                st.blacked_out += 1
                return
            frames = split_mavlink_frames(data)
            kept = [f for mid, f in frames if mid not in window.msg_ids]
            st.frames_cut += len(frames) - len(kept)
            if not kept:
                st.blacked_out += 1
                return
            data = b"".join(kept)
        if o.loss > 0.0 and self.rng.random() < o.loss:
            st.lost += 1
            return
        release = now + 1e-3 * (o.delay_ms + (self.rng.random() * o.jitter_ms if o.jitter_ms > 0 else 0.0))
        copies = 2 if (o.duplicate > 0.0 and self.rng.random() < o.duplicate) else 1
        st.duplicated += copies - 1
        held = self._held[direction]  # a datagram held back before this one
        self._held[direction] = None
        if o.reorder > 0.0 and held is None and self.rng.random() < o.reorder:
            st.reordered += 1
            self._held[direction] = (now + REORDER_MAX_HOLD_S, data)
            copies -= 1  # the held one is the first copy
        for _ in range(copies):
            self._schedule(release, direction, data)
        if held is not None:  # this is the next datagram: the held one goes right after it
            self._schedule(release, direction, held[1])

    def _send(self, direction: str, data: bytes) -> None:
        st = getattr(self.stats, direction)
        try:
            if direction == "forward":
                self.forward_sock.sendto(data, self.forward_addr)
            elif self.peer is None:
                st.no_peer += 1
                return
            else:
                self.listen_sock.sendto(data, self.peer)
        except (BlockingIOError, ConnectionRefusedError, OSError):
            st.lost += 1  # the kernel refused it: counted as lost on the way
            return
        st.forwarded += 1

    def inject(self, direction: str, data: bytes) -> bool:
        """Send ``data`` now as if it came from the other side (``forward``: to the forward side); counted as injected."""
        st = getattr(self.stats, direction)
        if direction == "back" and self.peer is None:
            return False
        try:
            if direction == "forward":
                self.forward_sock.sendto(data, self.forward_addr)
            else:
                self.listen_sock.sendto(data, self.peer)
        except OSError:
            return False
        st.injected += 1
        return True

    def deliver_due(self, now: float) -> None:
        """Send every queued datagram whose time has come (and held ones past their limit)."""
        for direction, held in self._held.items():
            if held is not None and now >= held[0]:
                self._held[direction] = None
                self._schedule(now, direction, held[1])
        q = self._queue
        while q and q[0][0] <= now:
            _, _, direction, data = heapq.heappop(q)
            self._send(direction, data)

    def next_event(self, now: float) -> float:
        times = [self._queue[0][0]] if self._queue else []
        times += [h[0] for h in self._held.values() if h is not None]
        return min(times) if times else now + 0.05

    # ------------------------------------------------------------------ loop
    def _drain(self, sock: socket.socket, direction: str) -> None:
        for _ in range(512):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable reported on a later recv
                continue
            if direction == "forward":
                self.peer = addr
            self.ingest(direction, data, self.clock())

    def step(self, max_wait_s: float = 0.05) -> None:
        now = self.clock()
        self.deliver_due(now)
        wait = min(max(0.0, self.next_event(now) - now), max_wait_s)
        readable, _, _ = select.select([self.listen_sock, self.forward_sock], [], [], wait)
        if self.listen_sock in readable:
            self._drain(self.listen_sock, "forward")
        if self.forward_sock in readable:
            self._drain(self.forward_sock, "back")
        self.deliver_due(self.clock())

    def run(self, stop: threading.Event, duration_s: float | None = None) -> None:
        t0 = self.clock()
        while not stop.is_set() and (duration_s is None or self.clock() - t0 < duration_s):
            self.step()

    def close(self) -> None:
        for s in (self.listen_sock, self.forward_sock):
            try:
                s.close()
            except OSError:
                pass


# ----------------------------------------------------------------------------- fuzzing
#: values a fuzzed float field takes (besides random ones): NaN, infinities, huge, tiny, zero
_SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e-38, 0.0, -0.0)
_INT_RANGES = {
    "uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
    "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1), "uint64_t": (0, 2**64 - 1), "int64_t": (-(2**63), 2**63 - 1),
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
    """

    def __init__(self, rng: np.random.Generator):
        from gameflight.link.connection import mavlink_module

        self.rng = rng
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
            return float(_SPECIAL_FLOATS[int(r.integers(len(_SPECIAL_FLOATS)))]) if r.random() < 0.7 else float(r.normal(0.0, 1e3))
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
        kind = self._pick(MAVLINK_MUTATIONS)
        frames = split_mavlink_frames(seed) if seed else []
        frame = bytearray(frames[0][1]) if frames and frames[0][0] is not None and frames[0][1][0] == _V2_START else None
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
        from gameflight.link.pose_wire import pack_pose_packet

        r = self.rng
        kind = self._pick(POSE_MUTATIONS)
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


def _udp_address(url: str, want: str, option: str) -> tuple[str, int]:
    from gameflight.link.connection import parse_url

    try:
        ep = parse_url(url)
    except LinkError as exc:
        raise InputError(f"{option}: {exc}") from None
    if ep.scheme != want:
        raise InputError(f"{option} {url!r}: the relay takes {want}:HOST:PORT here")
    return ep.host, ep.port


def relay_command(
    *,
    listen: str,
    forward: str,
    loss: float = 0.0,
    duplicate: float = 0.0,
    reorder: float = 0.0,
    delay_ms: float = 0.0,
    jitter_ms: float = 0.0,
    blackout: list[str] | None = None,
    origin: str = "first",
    seed: int = 0,
    duration: float | None = None,
    json_out: bool = False,
    console,
) -> RelayStats:
    """``gameflight relay``: run until ``duration``, SIGINT or SIGTERM; print the counters (a table or JSON)."""
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise InputError(f"--duration must be a positive number of seconds, not {duration!r}")
    try:
        options = RelayOptions(loss=loss, duplicate=duplicate, reorder=reorder, delay_ms=delay_ms, jitter_ms=jitter_ms,
                               blackouts=tuple(parse_blackout(b) for b in (blackout or [])), origin=origin)
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        raise InputError(f"relay option --{'-'.join(str(x) for x in err['loc']).replace('_', '-')}: {err['msg']}") from None
    relay = LossyRelay(_udp_address(listen, "udpin", "--listen"), _udp_address(forward, "udpout", "--forward"), options, np.random.default_rng(seed))
    stop = threading.Event()
    old = {}

    def _on_signal(_signum, _frame):
        stop.set()

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, _on_signal)
    if not json_out:
        host, port = relay.listen_address
        console.print(f"relay: {host}:{port} <-> {forward} | loss {loss:g}, duplicate {duplicate:g}, reorder {reorder:g}, "
                      f"delay {delay_ms:g} ms + jitter {jitter_ms:g} ms, seed {seed}, {len(options.blackouts)} blackout(s)")
    try:
        relay.run(stop, duration)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        relay.close()
    summary = relay.stats.as_dict()
    if json_out:
        print(json.dumps(summary, sort_keys=True))
    else:
        from rich.table import Table

        table = Table(title="relay counters (datagrams)")
        table.add_column("direction")
        names = list(summary["forward"])
        for n in names:
            table.add_column(n.replace("_", " "), justify="right")
        for d in ("forward", "back"):
            table.add_row(d, *(str(summary[d][n]) for n in names))
        console.print(table)
    return relay.stats
