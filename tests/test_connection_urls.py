"""MAVSDK-style connection URLs beside pymavlink's (issue 21), for both backends: each translated form opens in
pymavlink's mavutil as what MAVSDK's documentation says it means (listen / send / TCP client / TCP server /
serial), on real loopback sockets; and the MAVSDK backend spells each back in MAVSDK's documented form."""

from __future__ import annotations

import socket

import pytest

from gameflight.errors import LinkError
from gameflight.flight.mavsdk_backend import mavsdk_url
from gameflight.link.connection import Endpoint, parse_url, pymavlink_url

#: MAVSDK URL -> (pymavlink spelling, Endpoint, MAVSDK spelling the mavsdk backend opens)
CASES = [
    ("udp://:14540", "udpin:0.0.0.0:14540", Endpoint("udpin", "0.0.0.0", 14540), "udpin://0.0.0.0:14540"),
    ("udp://127.0.0.1:14541", "udpin:127.0.0.1:14541", Endpoint("udpin", "127.0.0.1", 14541), "udpin://127.0.0.1:14541"),
    ("udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540", Endpoint("udpin", "0.0.0.0", 14540), "udpin://0.0.0.0:14540"),
    ("udpin://:14540", "udpin:0.0.0.0:14540", Endpoint("udpin", "0.0.0.0", 14540), "udpin://0.0.0.0:14540"),
    ("udpout://10.0.0.2:14580", "udpout:10.0.0.2:14580", Endpoint("udpout", "10.0.0.2", 14580), "udpout://10.0.0.2:14580"),
    ("tcp://10.0.0.2:5760", "tcp:10.0.0.2:5760", Endpoint("tcp", "10.0.0.2", 5760), "tcpout://10.0.0.2:5760"),
    ("tcpout://10.0.0.2:5760", "tcp:10.0.0.2:5760", Endpoint("tcp", "10.0.0.2", 5760), "tcpout://10.0.0.2:5760"),
    ("tcpin://0.0.0.0:5760", "tcpin:0.0.0.0:5760", Endpoint("tcpin", "0.0.0.0", 5760), "tcpin://0.0.0.0:5760"),
    ("tcpin://:5760", "tcpin:0.0.0.0:5760", Endpoint("tcpin", "0.0.0.0", 5760), "tcpin://0.0.0.0:5760"),
    ("serial:///dev/ttyACM0:57600", "/dev/ttyACM0:57600", Endpoint("serial", device="/dev/ttyACM0", baud=57600),
     "serial:///dev/ttyACM0:57600"),
    ("serial:///dev/ttyUSB0:921600", "/dev/ttyUSB0:921600", Endpoint("serial", device="/dev/ttyUSB0", baud=921600),
     "serial:///dev/ttyUSB0:921600"),
]  # fmt: skip

#: pymavlink's own forms: unchanged
PYMAVLINK = ["udpin:0.0.0.0:14540", "udpout:127.0.0.1:14540", "udp:127.0.0.1:14550", "tcp:127.0.0.1:5760",
             "tcpin:0.0.0.0:5760", "/dev/ttyACM0:57600", "/dev/ttyUSB0,921600"]  # fmt: skip


@pytest.mark.parametrize("url, pym, endpoint, mavsdk", CASES)
def test_a_mavsdk_url_means_what_mavsdk_says(url, pym, endpoint, mavsdk):
    assert pymavlink_url(url) == pym
    assert parse_url(url) == endpoint
    assert parse_url(pym) == endpoint  # the same endpoint in either spelling
    assert mavsdk_url(url) == mavsdk == mavsdk_url(pym)


@pytest.mark.parametrize("url", PYMAVLINK)
def test_pymavlink_forms_are_kept(url):
    assert pymavlink_url(url) == url


@pytest.mark.parametrize(
    "url, message",
    [
        ("udpout://:14540", "expected udpout:HOST:PORT"),
        ("udp://", "expected udpin:HOST:PORT"),
        ("tcp://host", "expected tcp:HOST:PORT"),
        ("serial_flowcontrol:///dev/ttyACM0:57600", "flow control"),
        ("http://example.com:80", "unsupported connection URL"),
    ],
)
def test_a_bad_mavsdk_url_is_named(url, message):
    with pytest.raises(LinkError, match=message):
        parse_url(url)


def _free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.realtime
def test_translated_urls_open_in_mavutil_as_mavsdk_means():
    """Real loopback sockets through pymavlink's mavutil: ``udp://:P`` listens on every interface at P (a datagram
    sent there arrives); ``udpout://H:P`` sends to H:P; ``tcpin://:P`` accepts a TCP client; ``tcp://H:P``
    connects to a server at H:P."""
    from pymavlink import mavutil

    port = _free_port()
    conn = mavutil.mavlink_connection(pymavlink_url(f"udp://:{port}"), input=True)
    try:
        assert conn.port.getsockname() == ("0.0.0.0", port)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.sendto(b"x", ("127.0.0.1", port))
        conn.port.settimeout(2.0)
        assert conn.port.recvfrom(16)[0] == b"x"
    finally:
        conn.close()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(2.0)
        out = mavutil.mavlink_connection(pymavlink_url(f"udpout://127.0.0.1:{rx.getsockname()[1]}"))
        try:
            out.write(b"y")
            assert rx.recvfrom(16)[0] == b"y"
        finally:
            out.close()
    tport = _free_port(socket.SOCK_STREAM)
    server = mavutil.mavlink_connection(pymavlink_url(f"tcpin://:{tport}"))
    try:
        with socket.create_connection(("127.0.0.1", tport), timeout=2.0):
            pass  # the server accepted
    finally:
        server.close()
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(1)
        listener.settimeout(5.0)
        client = mavutil.mavlink_connection(pymavlink_url(f"tcp://127.0.0.1:{listener.getsockname()[1]}"))
        try:
            peer, _ = listener.accept()
            peer.close()
        finally:
            client.close()
