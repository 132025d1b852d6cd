"""MAVLink 2 message signing, verified in the order the spec and the C library use.

The spec (https://mavlink.io/en/guide/message_signing.html, mavlink-devguide
``en/guide/message_signing.md``) defines, for a frame whose incompat flag 0x01
(MAVLINK_IFLAG_SIGNED) is set, a 13-byte block after the CRC::

    link_id (uint8) | timestamp (uint48, little endian) | signature (6 bytes)

    signature = sha256_48(secret_key + header + payload + CRC + link-ID + timestamp)

``sha256_48`` is the first 6 bytes of the SHA-256 digest; ``header`` is the
10-byte MAVLink 2 header from the magic byte 0xFD on, so the signed bytes are the
whole frame except the 6 signature bytes. The timestamp counts 10 us ticks since
2015-01-01 00:00 UTC (Unix time 1420070400 s).

"Accepting Signed Packets": discard a frame whose computed signature does not
match, whose timestamp is not newer than the last one of its logical stream
``(SystemID, ComponentID, LinkID)``, or, for a stream not seen before, whose
timestamp is more than 6,000,000 ticks (one minute) behind the local timestamp.
"When a correctly signed message is decoded the timestamp should be replaced by
the timestamp of the incoming message if that timestamp is greater."

Why this module exists: pymavlink 2.4.50's ``MAVLink.check_signature`` stores
the stream's timestamp *before* it compares the signature, so one forged frame
with timestamp 2^48 - 1 and a wrong signature makes every later genuine frame
of that stream "old" (a denial of service without the key). The MAVLink C
library (``mavlink_signature_check`` in ``mavlink_helpers.h``) compares the
signature first and touches no state for a frame that fails; so does
:meth:`SignatureVerifier.check`. pymavlink *signs* correctly
(``MAVLink_message.sign_packet``); only its verification order is wrong.

Unsigned frames: the spec leaves it to the implementation which unsigned
packets to accept ("Accepting Unsigned Packets", e.g. RADIO_STATUS from a
telemetry radio). :class:`SignatureVerifier` accepts none unless their message
ids are given in ``accept_unsigned``; an *incorrectly* signed frame is never
accepted, whatever its id (the spec's "Accepting Incorrectly Signed Packets" is
an option this module does not offer).

Nothing here imports pymavlink: the functions work on raw frame bytes.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import struct
import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

__all__ = [
    "MAVLINK_IFLAG_SIGNED",
    "SIGNATURE_BLOCK_LEN",
    "MAVLINK_EPOCH_UNIX_S",
    "TICKS_PER_S",
    "NEW_STREAM_WINDOW_TICKS",
    "MAX_TIMESTAMP",
    "MAX_STREAMS",
    "MAX_AHEAD_TICKS",
    "Verdict",
    "SignatureBlock",
    "timestamp_now",
    "signature_48",
    "signature_block",
    "is_signed_v2",
    "resign",
    "SignatureVerifier",
]

MAGIC_V2 = 0xFD  #: first byte of a MAVLink 2 frame
HEADER_LEN_V2 = 10  #: magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
CRC_LEN = 2
MAVLINK_IFLAG_SIGNED = 0x01  #: incompat_flags bit: a 13-byte signature block follows the CRC
SIGNATURE_BLOCK_LEN = 13  #: link_id (1) + timestamp (6) + signature (6)
MAVLINK_EPOCH_UNIX_S = 1420070400  #: 2015-01-01 00:00:00 UTC, the signing epoch
TICKS_PER_S = 100_000  #: the timestamp unit is 10 us
NEW_STREAM_WINDOW_TICKS = 6_000_000  #: one minute: how far behind a new stream may start
MAX_TIMESTAMP = (1 << 48) - 1  #: the timestamp is 48 bits
MAX_STREAMS = 64  #: streams remembered per link (the C library's MAVLINK_MAX_SIGNING_STREAMS is 16)
#: how far ahead of the local clock (and of the wall clock) a frame's timestamp may be: one frame may advance the
#: link's state by at most this (a key holder whose clock is a day ahead would otherwise push the local timestamp a
#: day on, and every correct-clock sender's new stream would then be "stale" for a day)
MAX_AHEAD_TICKS = NEW_STREAM_WINDOW_TICKS


class Verdict(enum.Enum):
    """What :meth:`SignatureVerifier.check` decided about one frame."""

    ACCEPTED = "correctly signed, newer than its stream"
    ACCEPTED_UNSIGNED = "unsigned, of a message id accepted unsigned on purpose"
    UNSIGNED = "unsigned frame on a signed link"
    BAD_SIGNATURE = "signature does not match the key"
    REPLAYED = "timestamp not newer than the last one of its stream (a replay or an old frame)"
    STALE_STREAM = "a new stream whose timestamp is more than one minute behind ours"
    AHEAD = "timestamp more than one minute ahead of our clock (a sender whose clock is wrong, or a forged frame)"
    TOO_MANY_STREAMS = "more streams than this link remembers, none of them expired"
    MALFORMED = "not a complete MAVLink 2 frame"

    @property
    def accepted(self) -> bool:
        return self in (Verdict.ACCEPTED, Verdict.ACCEPTED_UNSIGNED)


class Clock(Protocol):
    """The local signing timestamp: any object with an int attribute ``timestamp`` (10 us ticks).

    pymavlink's ``MAVLinkSigning`` is one: sharing it keeps the timestamp of
    outgoing frames and the one the new-stream rule compares against the same.
    """

    timestamp: int


@dataclass
class _OwnClock:
    timestamp: int


@dataclass(frozen=True)
class SignatureBlock:
    """The 13 bytes after the CRC of a signed MAVLink 2 frame."""

    link_id: int
    timestamp: int  #: 10 us ticks since 2015-01-01 UTC
    signature: bytes  #: 6 bytes


def timestamp_now(unix_s: float | None = None) -> int:
    """The signing timestamp of a Unix time (now by default): 10 us ticks since 2015-01-01 UTC."""
    t = time.time() if unix_s is None else float(unix_s)
    return max(0, int((t - MAVLINK_EPOCH_UNIX_S) * TICKS_PER_S))


def is_signed_v2(frame: bytes) -> bool:
    """True if ``frame`` starts like a MAVLink 2 frame with the signed flag set."""
    return len(frame) >= 3 and frame[0] == MAGIC_V2 and bool(frame[2] & MAVLINK_IFLAG_SIGNED)


def _frame_length_ok(frame: bytes) -> bool:
    return (
        len(frame) >= HEADER_LEN_V2 + CRC_LEN + SIGNATURE_BLOCK_LEN
        and len(frame) == HEADER_LEN_V2 + frame[1] + CRC_LEN + SIGNATURE_BLOCK_LEN
    )


def signature_48(key: bytes, signed_part: bytes) -> bytes:
    """``sha256_48(secret_key + header + payload + CRC + link-ID + timestamp)``: the first 6 bytes of SHA-256.

    ``signed_part`` is the frame without its last 6 bytes (header from the
    0xFD magic, payload, CRC, link id, 6-byte timestamp).
    """
    if len(key) != 32:
        raise ValueError(f"a MAVLink 2 signing key has 32 bytes, got {len(key)}")
    return hashlib.sha256(bytes(key) + bytes(signed_part)).digest()[:6]


def signature_block(frame: bytes) -> SignatureBlock:
    """The link id, timestamp and signature of a signed MAVLink 2 frame (ValueError if it is not one)."""
    frame = bytes(frame)
    if not (is_signed_v2(frame) and _frame_length_ok(frame)):
        raise ValueError("not a complete signed MAVLink 2 frame")
    block = frame[-SIGNATURE_BLOCK_LEN:]
    lo, hi = struct.unpack("<IH", block[1:7])
    return SignatureBlock(link_id=block[0], timestamp=lo | (hi << 32), signature=block[7:])


def resign(key: bytes, frame: bytes, *, link_id: int, timestamp: int) -> bytes:
    """A signed frame with a new signature block (same header, payload and CRC), signed with ``key``.

    For tests and tools; the incompat flag is already part of the CRC, so only
    frames that are already signed can be re-signed.
    """
    frame = bytes(frame)
    signature_block(frame)  # validates the shape
    if not (0 <= timestamp <= MAX_TIMESTAMP and 0 <= link_id <= 255):
        raise ValueError("link_id is 8 bits and the timestamp 48 bits")
    head = frame[:-SIGNATURE_BLOCK_LEN] + struct.pack("<BQ", link_id, timestamp)[:7]
    return head + signature_48(key, head)


class SignatureVerifier:
    """Incoming-frame check of one signed link: signature first, then the timestamp rules.

    Parameters
    ----------
    key : 32 bytes, the shared secret
    clock : the local timestamp (see :class:`Clock`); by default its own, starting at
        :func:`timestamp_now` (or ``initial_timestamp``)
    accept_unsigned : message ids accepted *unsigned* on purpose (none by default)
    max_streams : how many ``(sysid, compid, link_id)`` streams are remembered. A stream whose last timestamp is
        more than one minute behind the local one has expired: it is forgotten when room is needed (a replay of it
        would be a new stream more than a minute behind: refused as stale all the same). A correctly signed frame
        of one more stream while every remembered one is live is refused (only key holders can create streams).
    wall_clock : callable returning the signing timestamp of the wall clock now (:func:`timestamp_now`; a test's
        own). A frame more than :data:`MAX_AHEAD_TICKS` ahead of both the local and the wall timestamp is refused
        (:attr:`Verdict.AHEAD`), so that no frame moves the link's state further than that.
    on_refused : callable ``(verdict, stream)``, called the first time each stream is refused for the link's state
        (AHEAD, STALE_STREAM, TOO_MANY_STREAMS): the link says so instead of dropping frames silently.

    Attributes
    ----------
    streams : dict (sysid, compid, link_id) -> last accepted timestamp
    counts : Counter of :class:`Verdict` names over every frame checked
    """

    def __init__(
        self,
        key: bytes,
        *,
        clock: Clock | None = None,
        initial_timestamp: int | None = None,
        accept_unsigned: Iterable[int] = (),
        max_streams: int = MAX_STREAMS,
        wall_clock=None,
        on_refused=None,
    ):
        key = bytes(key)
        if len(key) != 32:
            raise ValueError(f"a MAVLink 2 signing key has 32 bytes, got {len(key)}")
        self._key = key
        self.clock: Clock = (
            clock
            if clock is not None
            else _OwnClock(timestamp_now() if initial_timestamp is None else int(initial_timestamp))
        )
        self.accept_unsigned = frozenset(int(i) for i in accept_unsigned)
        self.max_streams = int(max_streams)
        self.streams: dict[tuple[int, int, int], int] = {}
        self.counts: Counter = Counter()
        self.last_verdict: Verdict | None = None
        self.wall_clock = wall_clock if wall_clock is not None else timestamp_now
        self.on_refused = on_refused
        self._said: set[tuple[str, tuple[int, int, int]]] = set()

    def check(self, frame: bytes) -> Verdict:
        """Decide about one whole MAVLink 2 frame (bytes from 0xFD to the end of the signature).

        Order (the spec's "Accepting Signed Packets", in the C library's order):
        1. the 48-bit signature is compared (constant time); a mismatch changes no state;
        2. a known stream needs a timestamp strictly greater than its last one (a repeat is a replay);
           a new stream needs one no more than 6,000,000 ticks behind the local timestamp (never taken behind the
           wall clock); any frame more than :data:`MAX_AHEAD_TICKS` ahead of it is refused (no frame moves the
           state further);
        3. only then the stream's timestamp is stored and the local timestamp raised to it.
        """
        verdict = self._check(bytes(frame))
        self.counts[verdict.name] += 1
        self.last_verdict = verdict
        return verdict

    def _check(self, frame: bytes) -> Verdict:
        if len(frame) < HEADER_LEN_V2 or frame[0] != MAGIC_V2:
            return Verdict.MALFORMED
        if not frame[2] & MAVLINK_IFLAG_SIGNED:
            msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
            return Verdict.ACCEPTED_UNSIGNED if msg_id in self.accept_unsigned else Verdict.UNSIGNED
        if not _frame_length_ok(frame):
            return Verdict.MALFORMED
        expected = signature_48(self._key, frame[:-6])
        if not hmac.compare_digest(expected, frame[-6:]):
            return Verdict.BAD_SIGNATURE
        block = signature_block(frame)
        stream = (frame[5], frame[6], block.link_id)
        now = self._now()
        if block.timestamp > now + MAX_AHEAD_TICKS:
            return self._refuse(Verdict.AHEAD, stream)
        last = self.streams.get(stream)
        if last is None:
            if block.timestamp + NEW_STREAM_WINDOW_TICKS < now:
                return self._refuse(Verdict.STALE_STREAM, stream)
            if len(self.streams) >= self.max_streams:
                self.expire()
                if len(self.streams) >= self.max_streams:
                    return self._refuse(Verdict.TOO_MANY_STREAMS, stream)
        elif block.timestamp <= last:
            return Verdict.REPLAYED
        self.streams[stream] = block.timestamp
        if block.timestamp > self.clock.timestamp:
            self.clock.timestamp = block.timestamp
        return Verdict.ACCEPTED

    def _now(self) -> int:
        """The local timestamp as the spec means it: never behind the wall clock."""
        return max(int(self.clock.timestamp), int(self.wall_clock()))

    def expire(self) -> int:
        """Forget the streams whose last timestamp is more than one minute behind the local one; how many.

        Safe: a replay of a forgotten stream is a new stream at least that far behind, refused as stale."""
        horizon = self._now() - NEW_STREAM_WINDOW_TICKS
        old = [s for s, ts in self.streams.items() if ts < horizon]
        for s in old:
            del self.streams[s]
        return len(old)

    def _refuse(self, verdict: Verdict, stream: tuple[int, int, int]) -> Verdict:
        key = (verdict.name, stream)
        if self.on_refused is not None and key not in self._said:
            self._said.add(key)
            self.on_refused(verdict, stream)
        return verdict

    def rejected(self) -> int:
        """How many frames were refused, over all reasons."""
        return sum(n for name, n in self.counts.items() if not Verdict[name].accepted)
