"""A set-up wait ends on time however much telemetry arrives (issue 22, item 8): after its "no autopilot"
error, with a vehicle still streaming, fly hung until SIGINT. ``MavConnection.recv_match`` checked its
deadline only when the socket was empty: a stream read no faster than it came kept it waiting for good.

Real loopback UDP and a real flooding process; wall-clock bounds.
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from gameflight.link.connection import MavConnection

pytestmark = pytest.mark.realtime

FLOOD = r"""
import os, sys, time
os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as m
import socket
mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
frame = bytes(mav.attitude_encode(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav))
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
end = time.monotonic() + float(sys.argv[2])
print("flooding", flush=True)
while time.monotonic() < end:
    for _ in range(200):
        s.sendto(frame, ("127.0.0.1", int(sys.argv[1])))
"""


def test_recv_match_returns_at_its_deadline_under_a_flood_of_other_messages():
    conn = MavConnection("udpin:127.0.0.1:0")
    flood = subprocess.Popen(
        [sys.executable, "-c", FLOOD, str(conn.local_port), "8"], stdout=subprocess.PIPE, text=True
    )
    try:
        assert flood.stdout.readline().strip() == "flooding"
        time.sleep(0.5)  # the socket is full
        t0 = time.monotonic()
        got = conn.recv_match("PARAM_VALUE", timeout=0.3)
        took = time.monotonic() - t0
        still_flooding = flood.poll() is None
    finally:
        flood.kill()
        flood.wait()
        conn.close()
    print(f"\nrecv_match(timeout=0.3) under a flood returned after {took:.3f} s ({conn.stats.received} messages read)")
    assert got is None and still_flooding
    assert took < 1.5, took  # before: until the flood stopped (8 s)
