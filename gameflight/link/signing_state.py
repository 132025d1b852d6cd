"""Signing timestamps that survive a restart: the replay window of a restarted vehicle, closed.

The MAVLink 2 signing spec accepts a frame of a stream it has not seen when
its timestamp is no more than one minute behind the local one. A vehicle that
restarts forgets its streams, so within that minute every signed frame
recorded before the restart is "new" again: replayed, the frames of a
finished ``fly`` session armed a restarted vehicle, switched it to OFFBOARD
and climbed it to 2.5 m (issue 11 item 3). The spec asks systems to persist
their timestamp; this module persists the local timestamp *and* the last
accepted timestamp of every stream, so that after a restart the known streams
continue where they were.

The state is saved every ``period_s`` (0.5 s) while it changes, and when the
link closes, atomically (a temporary file, then ``os.replace``; mode 0600).
A process killed between two saves loses at most ``period_s`` of stream
progress; :func:`restore` therefore raises every restored timestamp by a
reservation of ``period_s`` plus a margin (in the stream's own ticks), above
anything a sender could have sent before the crash. A genuine sender is
never refused for it: its clock has moved on by the time the restarted
vehicle listens (a restart takes longer than the reservation).

File format (JSON, at most 1 MB)::

    {"format": "gameflight-signing-state", "version": 1, "local_timestamp": T,
     "streams": [[sysid, compid, link_id, timestamp], ...]}
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from gameflight.errors import InputError
from gameflight.link.signing import MAX_AHEAD_TICKS, MAX_TIMESTAMP, TICKS_PER_S, SignatureVerifier
from gameflight.link.state_file import read_state_document, write_state_document

__all__ = [
    "SigningState",
    "load_signing_state",
    "save_signing_state",
    "restore",
    "SigningStateKeeper",
    "default_state_path",
    "RESERVATION_S",
    "SAVE_PERIOD_S",
]

FORMAT = "gameflight-signing-state"
VERSION = 1
MAX_BYTES = 1 << 20
#: how often a changed state is written while the link runs, s
SAVE_PERIOD_S = 0.5
#: how far every restored timestamp is raised, s of the stream's clock (the save period plus a margin)
RESERVATION_S = 1.0


@dataclass
class SigningState:
    """What a signed link must remember across restarts: its local timestamp and each stream's last one (ticks)."""

    local_timestamp: int = 0
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)


def default_state_path(key: bytes) -> Path:
    """Where a vehicle keeps the state of a key by default: ``$XDG_STATE_HOME/gameflight`` (``~/.local/state``),
    named by the key's fingerprint (the first 16 hex digits of its SHA-256, not the key)."""
    base = os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local", "state")
    return Path(base) / "gameflight" / f"signing-{hashlib.sha256(bytes(key)).hexdigest()[:16]}.json"


def _bad(path: Path, why: str) -> InputError:
    return InputError(
        f"signing state {path}: {why} (remove it to start afresh; replays of old sessions are then possible)"
    )


def load_signing_state(path: str | os.PathLike) -> SigningState | None:
    """The state saved at ``path``; None when there is no file yet; :class:`InputError` when it is not a valid one."""
    path = Path(path)
    doc = read_state_document(path, max_bytes=MAX_BYTES, fmt=FORMAT, version=VERSION, bad=_bad)
    if doc is None:
        return None
    local = doc.get("local_timestamp")
    streams = doc.get("streams")
    if not _is_timestamp(local) or not isinstance(streams, list):
        raise _bad(path, "has no valid local_timestamp and streams")
    out = SigningState(local_timestamp=int(local))
    for row in streams:
        if (
            not isinstance(row, list)
            or len(row) != 4
            or not all(isinstance(x, int) and not isinstance(x, bool) for x in row)
            or not all(0 <= x <= 255 for x in row[:3])
            or not _is_timestamp(row[3])
        ):
            raise _bad(path, f"has a bad stream entry {row!r:.60}")
        out.streams[(row[0], row[1], row[2])] = row[3]
    return out


def _is_timestamp(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= MAX_TIMESTAMP


def state_of(verifier: SignatureVerifier) -> SigningState:
    """What to save: the local timestamp and the live streams (expired ones are forgotten first: the file stays as
    small as the streams heard in the last minute)."""
    verifier.expire()
    return SigningState(local_timestamp=int(verifier.clock.timestamp), streams=dict(verifier.streams))


def save_signing_state(path: str | os.PathLike, state: SigningState) -> None:
    """Write ``state`` to ``path`` atomically (mode 0600); OSError if it cannot."""
    path = Path(path)
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "local_timestamp": int(state.local_timestamp),
        "streams": [[s, c, link, int(ts)] for (s, c, link), ts in sorted(state.streams.items())],
    }
    write_state_document(path, doc)


def restore(verifier: SignatureVerifier, state: SigningState, reservation_s: float = RESERVATION_S) -> list[str]:
    """Continue ``verifier`` from a saved state: every stream's timestamp, and the local one, raised by the
    reservation (never lowered below what the verifier has now). Returns what it had to correct, in words.

    A saved timestamp more than :data:`~gameflight.link.signing.MAX_AHEAD_TICKS` ahead of the wall clock (and of the
    verifier's) is none a correct clock sent: a tampered file, or a sender whose clock was wrong. Kept, it would
    lock out every correct-clock sender (a stream at 2^48 - 1 accepts nothing more; a local timestamp a day ahead
    makes every new stream "stale" for a day), so it is restored as the wall clock's now instead (plus the
    reservation: a recording made before the restart stays refused). Streams expired by then are not restored.
    """
    r = int(reservation_s * TICKS_PER_S)
    now = max(int(verifier.wall_clock()), 0)
    bound = max(now, int(verifier.clock.timestamp)) + MAX_AHEAD_TICKS
    notes = []
    ahead = [stream for stream, ts in state.streams.items() if ts > bound]
    if ahead:
        notes.append(
            f"{len(ahead)} stream timestamp{'s' if len(ahead) > 1 else ''} more than a minute ahead of the clock "
            f"(sys/comp/link {', '.join('/'.join(map(str, s)) for s in ahead[:4])}) restored at the clock's now"
        )
    local = state.local_timestamp
    if local > bound:
        notes.append(f"the local timestamp was {(local - now) / TICKS_PER_S:.0f} s ahead of the clock: restored at now")
        local = now
    for stream, ts in state.streams.items():
        ts = now if ts > bound else ts
        verifier.streams[stream] = max(verifier.streams.get(stream, 0), min(MAX_TIMESTAMP, ts + r))
    verifier.clock.timestamp = max(int(verifier.clock.timestamp), min(MAX_TIMESTAMP, local + r))
    expired = verifier.expire()
    if expired:
        notes.append(f"{expired} expired stream{'s' if expired > 1 else ''} (silent for over a minute) forgotten")
    return notes


class SigningStateKeeper:
    """Loads a verifier's state at start, saves it every ``period_s`` while it changes, and at :meth:`close`.

    A save that fails (a full disk) is counted in :attr:`errors` and retried at the next period: the link
    goes on (the replay window is then the time since the last good save).
    """

    def __init__(
        self,
        verifier: SignatureVerifier,
        path: str | os.PathLike,
        *,
        period_s: float = SAVE_PERIOD_S,
        clock=time.monotonic,
    ):
        self.verifier = verifier
        self.path = Path(path)
        self.period_s = float(period_s)
        self.clock = clock
        self.errors = 0
        self.saves = 0
        state = load_signing_state(self.path)
        self.restored = state is not None
        #: what restoring had to correct (timestamps ahead of the clock, expired streams), in words
        self.notes: list[str] = []
        if state is not None:
            self.notes = restore(verifier, state, reservation_s=max(RESERVATION_S, 2.0 * self.period_s))
        self._last = None
        self.save()  # the file exists from the start (and a path that cannot be written is known at once)
        self._next = self.clock() + self.period_s

    def _snapshot(self) -> tuple:
        return (self.verifier.clock.timestamp, tuple(sorted(self.verifier.streams.items())))

    def save(self) -> bool:
        snap = self._snapshot()
        if snap == self._last:
            return True
        try:
            save_signing_state(self.path, state_of(self.verifier))
        except OSError:
            self.errors += 1
            return False
        self._last = snap
        self.saves += 1
        return True

    def tick(self) -> None:
        """Call often (each loop turn): saves when a period has passed."""
        now = self.clock()
        if now >= self._next:
            self._next = now + self.period_s
            self.save()

    def close(self) -> None:
        self.save()
