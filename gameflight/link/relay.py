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
import select
import socket
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Optional, Protocol

import numpy as np

from gameflight.errors import LinkError

__all__ = ["RelayFaults", "DirectionStats", "RelayStats", "LossyRelay", "split_mavlink_frames"]

#: a held-back (reordered) datagram leaves at the latest this long after it arrived (s)
REORDER_MAX_HOLD_S = 0.05
_V2_START, _V1_START = 0xFD, 0xFE


class BlackoutWindow(Protocol):
    """A blackout window as the relay reads it (:class:`gameflight.config.relay.Blackout`)."""

    msg_ids: Optional[tuple[int, ...]]

    def active(self, t: float, direction: str) -> bool: ...


class RelayFaults(Protocol):
    """The faults the relay applies, as it reads them (:class:`gameflight.config.relay.RelayOptions`)."""

    loss: float
    duplicate: float
    reorder: float
    delay_ms: float
    jitter_ms: float
    blackouts: Sequence[BlackoutWindow]
    origin: str  #: "first" or "offboard"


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
    options : RelayFaults (a :class:`gameflight.config.relay.RelayOptions`)
    rng : numpy.random.Generator (seeded by the caller)
    clock : monotonic clock (s)
    """

    def __init__(
        self,
        listen: tuple[str, int],
        forward: tuple[str, int],
        options: RelayFaults,
        rng: np.random.Generator,
        clock: Callable[[], float] = time.monotonic,
    ):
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
        """Send ``data`` now as if it came from the other side (``forward``: to the forward side);
        counted as injected."""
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
