"""The UDP pose packet (gameflight.link.pose_wire): its documented layout, round trip and refusals."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from gameflight.link import pose_wire as pw

# ----------------------------------------------------------------- packet


def test_packet_layout_is_the_documented_little_endian_struct():
    data = pw.pack_pose_packet(7, 123456789, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0))
    assert len(data) == 44
    # docs/pose-feed.md: magic "GF", version, flags, uint32 seq, uint64 time_usec, 3 f32 position, 4 f32 quaternion
    assert data[:2] == b"GF" and data[2] == 1 and data[3] == 0
    assert struct.unpack_from("<I", data, 4)[0] == 7
    assert struct.unpack_from("<Q", data, 8)[0] == 123456789
    assert struct.unpack_from("<3f", data, 16) == (1.0, 2.0, 3.0)
    with_v = pw.pack_pose_packet(8, 1, (0, 0, 0), (1, 0, 0, 0), v=(0.5, -0.25, 2.0), ned=True)
    assert len(with_v) == 56 and with_v[3] == pw.FLAG_VELOCITY | pw.FLAG_NED
    assert struct.unpack_from("<3f", with_v, 44) == (0.5, -0.25, 2.0)


def test_packet_round_trip():
    pkt = pw.parse_pose_packet(pw.pack_pose_packet(3, 10, (1.5, -2.0, 0.25), (0.5, 0.5, 0.5, 0.5), v=(1, 2, 3)))
    assert pkt.seq == 3 and pkt.time_usec == 10 and not pkt.ned
    np.testing.assert_allclose(pkt.p, [1.5, -2.0, 0.25])
    np.testing.assert_allclose(pkt.q, [0.5, 0.5, 0.5, 0.5])
    np.testing.assert_allclose(pkt.v, [1, 2, 3])


@pytest.mark.parametrize(
    "mutate, reason",
    [
        (lambda d: d[:-1], "length"),
        (lambda d: d + b"\x00" * 12, "length"),  # 56 bytes without the velocity flag
        (lambda d: b"XY" + d[2:], "magic"),
        (lambda d: d[:2] + b"\x02" + d[3:], "version"),
        (lambda d: d[:3] + b"\x80" + d[4:], "flags"),
        (lambda d: d[:16] + struct.pack("<f", math.nan) + d[20:], "not finite"),
        (lambda d: d[:28] + struct.pack("<f", math.inf) + d[32:], "not finite"),
        (lambda d: d[:28] + struct.pack("<4f", 2.0, 0.0, 0.0, 0.0), "quaternion"),
    ],
)
def test_bad_packets_are_refused_with_their_reason(mutate, reason):
    good = pw.pack_pose_packet(1, 1000, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0))
    with pytest.raises(pw.PacketError) as exc:
        pw.parse_pose_packet(mutate(good))
    assert exc.value.reason == reason


def test_nan_velocity_is_refused():
    data = pw.pack_pose_packet(1, 1, (0, 0, 0), (1, 0, 0, 0), v=(0.0, math.nan, 0.0))
    with pytest.raises(pw.PacketError, match="not finite"):
        pw.parse_pose_packet(data)
