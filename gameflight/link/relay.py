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
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Callable, Literal, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from gameflight.errors import InputError, LinkError

__all__ = ["Blackout", "RelayOptions", "DirectionStats", "RelayStats", "LossyRelay", "parse_blackout", "split_mavlink_frames", "relay_command"]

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


@dataclass
class RelayStats:
    forward: DirectionStats = field(default_factory=DirectionStats)  #: from the listen side to the forward side
    back: DirectionStats = field(default_factory=DirectionStats)  #: from the forward side to the listen side
    first_datagram_s: float | None = None  #: clock time of the first datagram (origin of the blackouts)

    def as_dict(self) -> dict:
        return {"forward": asdict(self.forward), "back": asdict(self.back)}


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
        self._queue: list[tuple[float, int, str, bytes]] = []  # (release time, order, direction, data)
        self._order = 0
        self._held: dict[str, tuple[float, bytes] | None] = {"forward": None, "back": None}

    @property
    def listen_address(self) -> tuple[str, int]:
        return self.listen_sock.getsockname()

    # ------------------------------------------------------------------ faults
    def _elapsed(self, now: float) -> float:
        if self.stats.first_datagram_s is None:
            self.stats.first_datagram_s = now
        return now - self.stats.first_datagram_s

    def _schedule(self, release: float, direction: str, data: bytes) -> None:
        heapq.heappush(self._queue, (release, self._order, direction, data))
        self._order += 1

    def ingest(self, direction: str, data: bytes, now: float) -> None:
        """One datagram arrived (``forward``: on the listen socket; ``back``: on the forward socket)."""
        o, st = self.options, getattr(self.stats, direction)
        st.received += 1
        t = self._elapsed(now)
        for window in o.blackouts:
            if not window.active(t, direction):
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
                               blackouts=tuple(parse_blackout(b) for b in (blackout or [])))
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
