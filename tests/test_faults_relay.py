"""The lossy relay (``gameflight relay``) as a real process between two real UDP sockets on loopback.

What the relay does is measured from outside: numbered datagrams are sent
through it in both directions and counted where they arrive (losses against
the binomial law of the loss probability, duplicates and inversions by
sequence number, one-way delays by the clock of the same machine); MAVLink
frames cut by an id blackout are checked by pymavlink's own parser.
"""

from __future__ import annotations

import json
import math
import signal
import socket
import struct
import subprocess
import time

import numpy as np
import pytest

from conftest import ROOT, gameflight_cmd
from gameflight.link.relay import split_mavlink_frames

pytestmark = [pytest.mark.realtime, pytest.mark.slow]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start_relay(listen: int, forward: int, *args: str) -> subprocess.Popen:
    cmd = gameflight_cmd() + [
        "relay",
        "--listen",
        f"udpin:127.0.0.1:{listen}",
        "--forward",
        f"udpout:127.0.0.1:{forward}",
        "--json",
        *map(str, args),
    ]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stop_relay(proc: subprocess.Popen) -> dict:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def _sock(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    s.bind(("127.0.0.1", port))
    s.settimeout(0.5)
    return s


def _wait_up(a: socket.socket, relay_port: int, b: socket.socket, timeout: float = 15.0) -> tuple:
    """Ping through the relay until it answers (the process takes a moment to start); return B's view of the relay."""
    deadline = time.monotonic() + timeout
    b.settimeout(0.05)
    while time.monotonic() < deadline:
        a.sendto(b"ping", ("127.0.0.1", relay_port))
        try:
            data, addr = b.recvfrom(2048)
            if data == b"ping":
                b.settimeout(0.5)
                return addr
        except TimeoutError:
            continue
    raise AssertionError("the relay never forwarded")


def _drain(s: socket.socket, seconds: float) -> list[bytes]:
    out = []
    s.settimeout(0.05)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            out.append(s.recv(2048))
        except TimeoutError:
            pass
    return out


def _inversions(seqs: list[int]) -> int:
    return sum(1 for x, y in zip(seqs, seqs[1:]) if y < x)


def test_loss_duplicate_reorder_both_directions():
    n, loss, dup, reorder = 3000, 0.3, 0.1, 0.05
    listen, target = _free_port(), _free_port()
    a, b = _sock(), _sock(target)
    proc = _start_relay(listen, target, "--loss", loss, "--duplicate", dup, "--reorder", reorder, "--seed", 7)
    try:
        relay_addr = _wait_up(a, listen, b)
        _drain(b, 0.2)
        for i in range(n):  # forward: A -> relay -> B, and back: B -> relay -> A, interleaved
            a.sendto(struct.pack("<I", i) + b"f" * 40, ("127.0.0.1", listen))
            b.sendto(struct.pack("<I", i) + b"b" * 40, relay_addr)
            if i % 50 == 49:
                time.sleep(0.01)
        got_b = [struct.unpack_from("<I", d)[0] for d in _drain(b, 0.5) if d != b"ping"]
        got_a = [struct.unpack_from("<I", d)[0] for d in _drain(a, 0.1) if d != b"ping"]
    finally:
        stats = _stop_relay(proc)
        a.close()
        b.close()
    sd = math.sqrt(n * loss * (1 - loss))
    for got, d in ((got_b, "forward"), (got_a, "back")):
        unique = len(set(got))
        assert abs((n - unique) - n * loss) < 5 * sd, (d, n - unique)  # losses follow Binomial(n, 0.3)
        dups = len(got) - unique
        mean_dup = n * (1 - loss) * dup
        assert abs(dups - mean_dup) < 5 * math.sqrt(mean_dup), (d, dups)
        assert _inversions(got) > 0.2 * n * (1 - loss) * reorder, (d, _inversions(got))
        st = stats[d]
        # the relay's own counters agree with what arrived (loopback itself lost nothing)
        assert st["forwarded"] == len(got) + (1 if d == "forward" else 0)  # + the ping that got through
        assert st["received"] - st["lost"] + st["duplicated"] == st["forwarded"]


def test_delay_and_jitter_bound_the_one_way_time():
    listen, target = _free_port(), _free_port()
    a, b = _sock(), _sock(target)
    proc = _start_relay(listen, target, "--delay-ms", 20, "--jitter-ms", 10, "--seed", 3)
    try:
        _wait_up(a, listen, b)
        _drain(b, 0.2)
        delays = []  # one-way: the receiver is on the same clock
        for _i in range(60):
            t0 = time.monotonic()
            a.sendto(b"x", ("127.0.0.1", listen))
            b.settimeout(1.0)
            b.recv(64)
            delays.append(time.monotonic() - t0)
    finally:
        _stop_relay(proc)
        a.close()
        b.close()
    d = np.array(delays) * 1e3
    assert d.min() >= 20.0  # never sooner than the fixed delay
    assert np.percentile(d, 50) < 40.0  # about 20 + U(0, 10) ms (slack for a loaded machine)
    assert d.max() - d.min() > 4.0  # the jitter is there: the spread of U(0, 10) over 60 draws


def test_id_blackout_cuts_only_those_frames():
    """Blackout of HEARTBEAT (id 0) for 1 s: ATTITUDE frames packed in the same datagrams pass intact."""
    from gameflight.link.connection import mavlink_module

    mavutil = mavlink_module()
    mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    listen, target = _free_port(), _free_port()
    a, b = _sock(), _sock(target)
    proc = _start_relay(listen, target, "--blackout", "0.5:1.0:forward:0")
    try:
        a.sendto(b"", ("127.0.0.1", listen))  # the first datagram starts the relay's clock
        _wait_up(a, listen, b)
        t0 = time.monotonic()
        sent_at = []
        while time.monotonic() - t0 < 2.2:
            hb = mav.heartbeat_encode(2, 12, 0, 0, 0).pack(mav)
            att = mav.attitude_encode(int(1e3 * (time.monotonic() - t0)), 0.1, 0.2, 0.3, 0, 0, 0).pack(mav)
            a.sendto(bytes(hb) + bytes(att), ("127.0.0.1", listen))
            sent_at.append(time.monotonic() - t0)
            time.sleep(0.02)
        raw = _drain(b, 0.3)
    finally:
        stats = _stop_relay(proc)
        a.close()
        b.close()
    parser = mavutil.mavlink.MAVLink(None)
    parser.robust_parsing = True
    heartbeats, attitudes, bad = [], [], 0
    for d in raw:
        if d == b"ping":
            continue
        for m in parser.parse_buffer(d) or []:
            if m.get_type() == "BAD_DATA":
                bad += 1
            elif m.get_type() == "HEARTBEAT":
                heartbeats.append(m)
            elif m.get_type() == "ATTITUDE":
                attitudes.append(m.time_boot_ms * 1e-3)
    assert bad == 0
    assert len(attitudes) == len(sent_at)  # none lost, none damaged
    # about 1 s of heartbeats (50 Hz) is missing, and the rest arrived
    assert 40 <= len(sent_at) - len(heartbeats) <= 55, len(heartbeats)
    assert stats["forward"]["frames_cut"] == len(sent_at) - len(heartbeats)


def test_split_mavlink_frames_v1_v2_and_signed():
    from gameflight.link.connection import mavlink_module

    mavutil = mavlink_module()
    mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = bytes(mav.heartbeat_encode(2, 12, 0, 0, 0).pack(mav))
    sat = bytes(mav.set_attitude_target_encode(1, 1, 1, 128, [1, 0, 0, 0], 0.1, 0.2, 0.3, 0.5).pack(mav))
    signer = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    signed = bytes(signer.heartbeat_encode(2, 12, 0, 0, 0).pack(signer))
    assert len(signed) == len(hb) + 13
    v1 = bytes([0xFE, 9, 0, 1, 1, 0]) + bytes(9) + b"\x00\x00"
    frames = split_mavlink_frames(hb + signed + sat + v1 + b"\x01\x02")
    assert [mid for mid, _ in frames] == [0, 0, 82, 0, None]
    assert b"".join(f for _, f in frames) == hb + signed + sat + v1 + b"\x01\x02"
    assert split_mavlink_frames(hb[:-3]) == [(None, hb[:-3])]  # cut short: passed whole, never parsed past its end
