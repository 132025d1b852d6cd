"""Signing timestamps kept across a restart (gameflight/link/signing_state.py): the verifier's side, no sockets.

A verifier that forgets its streams takes any frame less than a minute old as a new stream (the spec's
window): replays of a session recorded before a restart pass. Restored from the saved state (raised by the
reservation), the same frames are old frames of a known stream. Real processes: tests/test_safety_replay.py.
"""

from __future__ import annotations

import json
import os

import pytest

from gameflight.errors import InputError
from gameflight.link.connection import mavlink_module
from gameflight.link.signing import TICKS_PER_S, SignatureVerifier, Verdict, signature_block, timestamp_now
from gameflight.link.signing_state import (
    SigningStateKeeper,
    default_state_path,
    load_signing_state,
    restore,
    save_signing_state,
    state_of,
)

KEY = bytes(range(32))


def _signer(sysid: int = 255, compid: int = 190, timestamp: int | None = None):
    mav = mavlink_module().mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key = KEY
    mav.signing.link_id = 0
    mav.signing.timestamp = timestamp_now() if timestamp is None else timestamp
    mav.signing.sign_outgoing = True
    return mav


def _frame(mav) -> bytes:
    return bytes(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav))


def test_a_forgetful_restart_accepts_the_replay_a_restored_one_refuses_it(tmp_path):
    mav = _signer()
    session = [_frame(mav) for _ in range(50)]
    before = SignatureVerifier(KEY)
    saved_after = 30  # the last save happened here; the 20 frames after it were never saved (a crash)
    for i, f in enumerate(session):
        assert before.check(f) is Verdict.ACCEPTED
        if i == saved_after:
            save_signing_state(tmp_path / "state.json", state_of(before))
    forgetful = SignatureVerifier(KEY)
    assert all(forgetful.check(f).accepted for f in session)  # the spec's one-minute window: all "new"
    restored = SignatureVerifier(KEY)
    restore(restored, load_signing_state(tmp_path / "state.json"), reservation_s=1.0)
    assert [restored.check(f) for f in session] == [Verdict.REPLAYED] * 50  # the unsaved tail too
    later = _signer(timestamp=signature_block(session[-1]).timestamp + int(1.5 * TICKS_PER_S))
    assert restored.check(_frame(later)) is Verdict.ACCEPTED  # the sender's clock moved on: accepted


def test_state_round_trips_and_the_local_clock_never_goes_back(tmp_path):
    v = SignatureVerifier(KEY)
    v.check(_frame(_signer()))
    path = tmp_path / "s.json"
    save_signing_state(path, state_of(v))
    assert oct(os.stat(path).st_mode & 0o777) == "0o600"
    st = load_signing_state(path)
    assert st.streams == v.streams and st.local_timestamp == v.clock.timestamp
    w = SignatureVerifier(KEY, initial_timestamp=st.local_timestamp + 10**9)
    restore(w, st, reservation_s=1.0)
    assert w.clock.timestamp == st.local_timestamp + 10**9  # raised, never lowered


@pytest.mark.parametrize(
    "content, words",
    [
        (b"not json", "is not JSON"),
        (json.dumps({"format": "x", "version": 1}).encode(), "is not a gameflight-signing-state"),
        (
            json.dumps(
                {"format": "gameflight-signing-state", "version": 1, "local_timestamp": 1, "streams": [[1, 2, 300, 4]]}
            ).encode(),
            "bad stream entry",
        ),
        (
            json.dumps(
                {"format": "gameflight-signing-state", "version": 1, "local_timestamp": -5, "streams": []}
            ).encode(),
            "no valid local_timestamp",
        ),
    ],
)
def test_a_bad_state_file_is_refused_naming_it(tmp_path, content, words):
    path = tmp_path / "s.json"
    path.write_bytes(content)
    with pytest.raises(InputError, match=words):
        load_signing_state(path)


def test_a_symlink_or_a_directory_is_refused(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(InputError, match="not a regular file"):
        load_signing_state(tmp_path / "d")
    (tmp_path / "link").symlink_to(tmp_path / "elsewhere.json")
    with pytest.raises(InputError, match="cannot be read"):
        load_signing_state(tmp_path / "link")


def test_the_keeper_saves_at_start_on_its_period_and_at_close(tmp_path):
    now = [0.0]
    v = SignatureVerifier(KEY)
    keeper = SigningStateKeeper(v, tmp_path / "k.json", period_s=0.5, clock=lambda: now[0])
    assert keeper.saves == 1 and not keeper.restored  # the file exists from the start
    mav = _signer()
    v.check(_frame(mav))
    now[0] = 0.2
    keeper.tick()
    assert keeper.saves == 1  # not yet a period
    now[0] = 0.6
    keeper.tick()
    assert keeper.saves == 2 and load_signing_state(tmp_path / "k.json").streams == v.streams
    v.check(_frame(mav))
    keeper.close()
    assert load_signing_state(tmp_path / "k.json").streams == v.streams
    again = SigningStateKeeper(SignatureVerifier(KEY), tmp_path / "k.json")
    assert again.restored


def test_the_default_path_names_the_fingerprint_not_the_key(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    path = default_state_path(KEY)
    assert path.parent == tmp_path / "gameflight"
    assert KEY.hex() not in str(path) and len(path.stem.split("-")[1]) == 16


# ---------------------------------------------------------------- issue 22 item 7: a bounded state


class _Wall:
    """A wall clock the test moves (signing ticks)."""

    def __init__(self, ts: int):
        self.ts = ts

    def __call__(self) -> int:
        return self.ts


def test_a_key_holder_a_day_ahead_cannot_lock_out_correct_clock_sessions_after_a_restart(tmp_path):
    """Before: the day-ahead frame was accepted, the local timestamp jumped a day and was saved; after a restart
    every correct-clock session was a "stale" new stream. Now the frame is refused (AHEAD), said once, and the
    state does not move."""
    now = timestamp_now()
    said = []
    vehicle = SignatureVerifier(KEY, wall_clock=_Wall(now), on_refused=lambda v, s: said.append((v, s)))
    ahead = _signer(sysid=200, timestamp=now + 86_400 * TICKS_PER_S)
    assert [vehicle.check(_frame(ahead)) for _ in range(3)] == [Verdict.AHEAD] * 3
    assert said == [(Verdict.AHEAD, (200, 190, 0))]  # once per stream and reason
    assert vehicle.clock.timestamp < now + TICKS_PER_S and (200, 190, 0) not in vehicle.streams
    save_signing_state(tmp_path / "state.json", state_of(vehicle))
    restarted = SignatureVerifier(KEY, wall_clock=_Wall(now + 5 * TICKS_PER_S))
    restore(restarted, load_signing_state(tmp_path / "state.json"))
    assert restarted.check(_frame(_signer(sysid=255, timestamp=now + 5 * TICKS_PER_S))) is Verdict.ACCEPTED
    # a frame at most a minute ahead is still a correct sender's (clocks differ a little): accepted
    assert restarted.check(_frame(_signer(sysid=254, timestamp=now + 50 * TICKS_PER_S))) is Verdict.ACCEPTED


@pytest.mark.parametrize("what", ["local", "stream"])
def test_a_tampered_timestamp_in_the_file_is_restored_at_the_clocks_now(tmp_path, what):
    """A file with the local timestamp a day ahead (written by the old code after a day-ahead sender), or a stream
    at 2^48 - 1 (tampered): restored at the wall clock's now plus the reservation, said in words; fly's stream goes
    on a second later. Before, the stream accepted nothing ever again."""
    now = timestamp_now()
    state = {"local": {"local_timestamp": now + 86_400 * TICKS_PER_S, "streams": []},
             "stream": {"local_timestamp": now, "streams": [[255, 190, 0, (1 << 48) - 1]]}}[what]  # fmt: skip
    doc = {"format": "gameflight-signing-state", "version": 1, **state}
    (tmp_path / "state.json").write_text(json.dumps(doc))
    os.chmod(tmp_path / "state.json", 0o600)
    restarted = SignatureVerifier(KEY, wall_clock=_Wall(now))
    notes = restore(restarted, load_signing_state(tmp_path / "state.json"), reservation_s=1.0)
    assert len(notes) == 1 and "ahead of the clock" in notes[0]
    assert restarted.check(_frame(_signer(timestamp=now - TICKS_PER_S))).name in (
        "REPLAYED",
        "STALE_STREAM",
        "ACCEPTED",
    )
    assert restarted.check(_frame(_signer(timestamp=now + 2 * TICKS_PER_S))) is Verdict.ACCEPTED


def test_expired_streams_make_room_and_live_ones_are_refused_with_a_word(tmp_path):
    """64 streams heard more than a minute ago no longer fill the table (before: the 65th stream was refused
    silently for ever); 64 live streams still refuse a 65th, and the link is told."""
    now = timestamp_now()
    said = []
    v = SignatureVerifier(KEY, wall_clock=_Wall(now), on_refused=lambda verdict, s: said.append(verdict))
    for sysid in range(64):
        assert v.check(_frame(_signer(sysid=sysid, timestamp=now))) is Verdict.ACCEPTED
    later = now + 61 * TICKS_PER_S  # a minute later: all 64 expired
    v.wall_clock = _Wall(later)
    assert v.check(_frame(_signer(sysid=100, timestamp=later))) is Verdict.ACCEPTED
    assert len(v.streams) == 1 and said == []
    save_signing_state(tmp_path / "state.json", state_of(v))
    assert len(load_signing_state(tmp_path / "state.json").streams) == 1  # the file holds the live streams only
    for sysid in range(101, 164):
        assert v.check(_frame(_signer(sysid=sysid, timestamp=later))) is Verdict.ACCEPTED
    assert v.check(_frame(_signer(sysid=200, timestamp=later))) is Verdict.TOO_MANY_STREAMS
    assert said == [Verdict.TOO_MANY_STREAMS]
    # a replay of an expired stream is a new stream more than a minute behind: refused as stale
    assert v.check(_frame(_signer(sysid=5, timestamp=now + 1))) is Verdict.STALE_STREAM
