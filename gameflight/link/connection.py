"""The one pymavlink adapter: a MAVLink 2 connection opened from a URL.

Everything in gameflight that touches pymavlink goes through this module;
pymavlink is imported here (lazily, on first use) with ``MAVLINK20=1`` set
first, so the wire protocol is MAVLink 2 from the first byte.

URLs (pymavlink's forms, plus MAVSDK's ``scheme://`` forms, translated by :func:`pymavlink_url`)::

    udpin:HOST:PORT      listen on HOST:PORT, reply to whoever sent (udpin://0.0.0.0:14540, udp://:14540 too)
    udpout:HOST:PORT     send to HOST:PORT (PX4 SITL's offboard port is 14540; udpout://HOST:PORT)
    udp:HOST:PORT        same as udpin
    tcp:HOST:PORT        TCP client (tcp://, tcpout://);  tcpin:HOST:PORT  TCP server (one client; tcpin://)
    /dev/ttyACM0[:BAUD]  serial device (also /dev/ttyUSB0,921600 and serial:///dev/ttyACM0:57600)

A connection counts what it sent and received, can verify and sign messages
(MAVLink 2 signing, a 32-byte key), and can write a telemetry log (``.tlog``:
each message preceded by its 64-bit big-endian time in microseconds since
the Unix epoch, both directions, as MAVProxy writes it).

Signing: outgoing frames are signed by pymavlink (its ``sign_packet`` follows
the spec). Incoming signed frames are checked by
:class:`gameflight.link.signing.SignatureVerifier` (signature first, then the
per-stream timestamp rules), installed as the pymavlink parser's
``check_signature`` on this connection's own ``MAVLink`` object: pymavlink's
``decode`` calls it after the CRC check for every signed frame on every
transport (UDP, TCP, serial), and its ``allow_unsigned_callback`` decides about
unsigned frames (none accepted unless asked) and never lets an incorrectly
signed frame through. pymavlink's own ``check_signature`` is never called: it
stores the stream timestamp before comparing the signature (see
:mod:`gameflight.link.signing`).

Exclusive bind: a ``udpin`` socket is bound without SO_REUSEADDR (pymavlink's own
sets it), so a second process on the same port is refused (:class:`LinkError`,
"already in use: another controller ... holds udpin:HOST:PORT") instead of
sharing the vehicle's telemetry.

Arrival stamps: on UDP the kernel stamps each datagram as it enters the socket
(``SO_TIMESTAMPNS``, :mod:`gameflight.link.arrival`); :attr:`MavConnection.last_arrival_wall_s`
is that stamp for the message :meth:`MavConnection.recv` returned last, so a message that
waited in the socket (a stopped flyer) carries its real age, not the instant it was read.

Peer locking (``lock_peer=True``, udpin only): pymavlink's udpin keeps every
sender as a peer forever and sends every frame to all of them. A locked
connection instead adds no peer until the first HEARTBEAT of an autopilot
component (component 1, autopilot not MAV_AUTOPILOT_INVALID; on a signed link
only a correctly signed one) arrives; its source address becomes the only
peer. Until then nothing is sent at all (frames are counted in
``stats.held``); afterwards datagrams from any other address are dropped
before parsing (``stats.foreign``) and nothing is sent to them.
"""

from __future__ import annotations

import errno
import hashlib
import os
import re
import socket
import stat
import struct
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gameflight.errors import InputError, LinkError
from gameflight.link import px4
from gameflight.link.arrival import enable_kernel_timestamps, recv_stamped
from gameflight.link.logfile import LogSink, create_log
from gameflight.link.signing import MAVLINK_IFLAG_SIGNED, SIGNATURE_BLOCK_LEN, SignatureVerifier, Verdict, is_signed_v2
from gameflight.link.state_file import read_regular

__all__ = [
    "Endpoint",
    "parse_url",
    "pymavlink_url",
    "check_url",
    "MavConnection",
    "open_connection",
    "mavlink_module",
    "signing_key_from_passphrase",
    "load_signing_key",
    "SIGNING_KEY_FORMAT",
    "ack_addressed_to",
    "MAVLINK1_MAGIC",
]

MAVLINK1_MAGIC = 0xFE  #: first byte of a MAVLink 1 frame (MAVLink 2: 0xFD)
_SCHEMES = ("udpin", "udpout", "udp", "tcp", "tcpin", "serial")
_DEFAULT_BAUD = 57600


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection URL."""

    scheme: str  #: one of udpin, udpout, tcp, tcpin, serial
    host: str = ""  #: IP address or name (network schemes)
    port: int = 0  #: UDP/TCP port (network schemes)
    device: str = ""  #: serial device path (serial)
    baud: int = _DEFAULT_BAUD  #: serial baud rate

    @property
    def pymavlink_device(self) -> str:
        """The device string pymavlink's ``mavlink_connection`` takes."""
        if self.scheme == "serial":
            return self.device
        return f"{self.scheme}:{self.host}:{self.port}"

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"{self.device}:{self.baud}"
        return f"{self.scheme}:{self.host}:{self.port}"


#: MAVSDK's URL schemes (``scheme://...``, cli_arg.cpp; ``udp://`` and ``tcp://`` its deprecated spellings of
#: ``udpin://`` and ``tcpout://``) -> pymavlink's (mavutil: ``udpin:`` listens, ``udpout:`` sends, ``tcp:`` is a
#: client, ``tcpin:`` a server)
_MAVSDK_SCHEMES = {
    "udp": "udpin",
    "udpin": "udpin",
    "udpout": "udpout",
    "tcp": "tcp",
    "tcpout": "tcp",
    "tcpin": "tcpin",
}


def pymavlink_url(url: str) -> str:
    """A connection URL in pymavlink's spelling: MAVSDK's ``scheme://`` forms translated, pymavlink's kept.

    ==================================  =====================================================
    MAVSDK                              pymavlink (what it means)
    ==================================  =====================================================
    ``udp://:14540``, ``udp://H:P``     ``udpin:0.0.0.0:14540``, ``udpin:H:P`` (listen; no host: every interface)
    ``udpin://0.0.0.0:14540``           ``udpin:0.0.0.0:14540`` (listen)
    ``udpout://H:P``                    ``udpout:H:P`` (send to H:P)
    ``tcp://H:P``, ``tcpout://H:P``     ``tcp:H:P`` (connect to a TCP server)
    ``tcpin://H:P``, ``tcpin://:P``     ``tcpin:H:P`` (TCP server; no host: every interface)
    ``serial:///dev/ttyACM0:57600``     ``/dev/ttyACM0:57600``
    ==================================  =====================================================

    Also ``tcpout:H:P`` (rust-mavlink's spelling) is ``tcp:H:P``. The one place URLs are translated: the pymavlink
    backend opens the result, the MAVSDK backend (:func:`gameflight.flight.mavsdk_backend.mavsdk_url`) spells the
    parsed :class:`Endpoint` back in MAVSDK's form. ``serial_flowcontrol://`` is refused (pymavlink sets no flow
    control from a URL).
    """
    text = str(url).strip()
    m = re.match(r"^([a-z_]+)://(.*)$", text)
    if m is None:
        m2 = re.match(r"^tcpout:(?!//)(.*)$", text)
        return f"tcp:{m2.group(1)}" if m2 else text
    scheme, rest = m.group(1), m.group(2)
    if scheme == "serial":
        return rest  # serial:///dev/ttyACM0:57600 -> /dev/ttyACM0:57600 (a COM port: serial://COM3:57600)
    if scheme == "serial_flowcontrol":
        raise LinkError(f"{text!r}: serial with flow control is not supported; use serial://DEVICE:BAUD")
    if scheme not in _MAVSDK_SCHEMES:
        return text  # parse_url names what is wrong
    target = _MAVSDK_SCHEMES[scheme]
    if rest.startswith(":") and target in ("udpin", "tcpin"):
        rest = "0.0.0.0" + rest  # MAVSDK: an empty bind host is every interface
    return f"{target}:{rest}"


def parse_url(url: str) -> Endpoint:
    """Parse a connection URL (see the module docstring); raise :class:`LinkError` if it is not one.

    Log files and other pymavlink device kinds are refused on purpose: a
    typo must not silently open a file.
    """
    text = str(url).strip()
    if not text:
        raise LinkError("empty connection URL")
    if not text.startswith("serial:"):  # serial:DEVICE and MAVSDK's serial://DEVICE are parsed below as they are
        text = pymavlink_url(text)
    m = re.match(r"^([a-z]+):(?://)?(.*)$", text)
    if m and m.group(1) in _SCHEMES:
        scheme, rest = m.group(1), m.group(2)
    elif text.startswith("/dev/") or re.match(r"^COM\d+", text):
        scheme, rest = "serial", text
    else:
        raise LinkError(
            f"unsupported connection URL {text!r}: use udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
            "tcpin:HOST:PORT or a serial device such as /dev/ttyACM0:57600 (or MAVSDK's udpin://HOST:PORT, "
            "udp://:PORT, udpout://HOST:PORT, tcpout://HOST:PORT, tcpin://HOST:PORT, serial:///dev/ttyACM0:57600)"
        )
    if scheme == "serial":
        sm = re.match(r"^(.+?)(?:[:,](\d+))?$", rest)
        if not sm or not sm.group(1):
            raise LinkError(f"bad serial device in {text!r}")
        return Endpoint("serial", device=sm.group(1), baud=int(sm.group(2) or _DEFAULT_BAUD))
    if scheme == "udp":
        scheme = "udpin"
    hm = re.match(r"^([A-Za-z0-9_.\-]+):(\d{1,5})$", rest)
    if not hm or not (0 <= int(hm.group(2)) <= 65535):
        raise LinkError(f"bad address in connection URL {text!r}: expected {scheme}:HOST:PORT")
    return Endpoint(scheme, host=hm.group(1), port=int(hm.group(2)))


def check_url(url: str) -> Endpoint:
    """:func:`parse_url`, and for a serial link that its device exists and is one (:class:`LinkError`, exit 3).

    Cheap and local (no port is opened): ``fly`` calls it before the mission is planned, so that a
    typo in ``--connection`` or an unplugged autopilot is reported at once.
    """
    ep = parse_url(url)
    if ep.scheme == "serial" and ep.device.startswith("/"):  # COM3 and the like: only opening tells
        try:
            st = os.stat(ep.device)
        except FileNotFoundError:
            raise LinkError(
                f"serial device {ep.device} does not exist: is the autopilot plugged in and powered? "
                "(its USB port is usually /dev/ttyACM0, a telemetry radio /dev/ttyUSB0)"
            ) from None
        except OSError as exc:
            raise LinkError(f"cannot open the serial device {ep.device}: {exc.strerror or exc}") from None
        if not stat.S_ISCHR(st.st_mode):
            raise LinkError(f"{ep.device} is not a serial device (not a character device)")
    return ep


def mavlink_module():
    """pymavlink's ``mavutil`` with the MAVLink 2 dialect loaded (imports it on first call)."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    if getattr(mavutil.mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0":
        mavutil.set_dialect(mavutil.current_dialect)
    return mavutil


def signing_key_from_passphrase(passphrase: str) -> bytes:
    """A 32-byte signing key from a passphrase, SHA-256 as MAVProxy's ``signing setup`` does."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


#: what a signing key file may hold (docs/safety.md)
SIGNING_KEY_FORMAT = "32 raw bytes, or 64 hexadecimal characters (surrounding whitespace ignored)"


#: the largest signing key file read (a key is 32 bytes or 64 hex characters; a comment-free file is far smaller)
MAX_SIGNING_KEY_FILE_BYTES = 4096


def _bad_key_file(path: Path, why: str) -> InputError:
    return InputError(f"signing key file {path} {why}")


def load_signing_key(path: str | os.PathLike) -> bytes:
    """Read a MAVLink 2 signing key file: 32 raw bytes, or 64 hex characters (a trailing newline is fine).

    Raises
    ------
    InputError
        The file is missing or unreadable, or holds anything else (exit 2).
    """
    path = Path(path)
    try:  # a regular file of at most 4 kB: /dev/zero ran out of memory, a FIFO hung (issue 22 item 9)
        raw = read_regular(path, max_bytes=MAX_SIGNING_KEY_FILE_BYTES, bad=_bad_key_file)
    except FileNotFoundError:
        raise InputError(f"signing key file not found: {path}") from None
    if len(raw) == 32:
        return raw
    text = raw.strip()
    if len(text) == 64 and re.fullmatch(rb"[0-9A-Fa-f]{64}", text):
        return bytes.fromhex(text.decode("ascii"))
    raise InputError(f"signing key file {path}: {len(raw)} bytes that are not a key; expected {SIGNING_KEY_FORMAT}")


def _bind_exclusive(endpoint: Endpoint) -> socket.socket:
    """The UDP socket of a udpin link, bound WITHOUT SO_REUSEADDR / SO_REUSEPORT (one controller per vehicle).

    pymavlink's own udpin sets SO_REUSEADDR, so a second process on the same port binds
    silently and takes part of the telemetry (Linux shares the datagrams between such
    sockets). Bound exclusively, a second bind fails with EADDRINUSE, whatever the other
    socket set: :class:`LinkError` (exit 3) naming the port.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((endpoint.host, endpoint.port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise LinkError(
                f"UDP port {endpoint.port} on {endpoint.host} is already in use: another controller "
                f"(another gameflight fly, a ground station) holds {endpoint}; one controller per vehicle"
            ) from None
        raise LinkError(f"cannot open {endpoint}: {exc.strerror or exc}") from None
    sock.setblocking(False)
    return sock


def _tlog_stamp() -> bytes:
    return struct.pack(">Q", int(time.time() * 1e6))


@dataclass
class LinkStats:
    """Counters of one connection."""

    sent: int = 0  #: messages sent
    received: int = 0  #: valid messages received
    bad: int = 0  #: undecodable data or rejected signatures
    by_type: dict[str, int] = field(default_factory=dict)  #: received messages per type
    #: signed link: every verdict of the signature check by name (UNSIGNED, BAD_SIGNATURE, REPLAYED, ...)
    signing: Counter = field(default_factory=Counter)
    foreign: int = 0  #: locked udpin: datagrams from an address other than the locked peer (dropped unparsed)
    held: int = 0  #: locked udpin: frames not sent because no peer was locked yet
    tlog_errors: int = 0  #: tlog writes that failed (a full disk); the tlog stops at the first

    @property
    def unsigned_dropped(self) -> int:
        """Unsigned frames dropped on a signed link."""
        return self.signing.get("UNSIGNED", 0)


def ack_addressed_to(msg, source: tuple[int, int]) -> bool:
    """Whether a COMMAND_ACK answers a command sent from ``source`` (system, component).

    ``target_system``/``target_component`` are MAVLink 2 extension fields of COMMAND_ACK (#77): "the
    system/component that sent the command for which this COMMAND_ACK is an acknowledgement". On a MAVLink 2
    frame both must equal ``source``; a MAVLink 1 frame cannot carry them (they decode as 0) and counts with
    0/0, and only then: a MAVLink 2 ACK with 0/0, or with another ground station's ids, is not ours.
    """
    target = (int(msg.target_system), int(msg.target_component))
    if target == (int(source[0]), int(source[1])):
        return True
    buf = msg.get_msgbuf() if hasattr(msg, "get_msgbuf") else None
    mavlink1 = bool(buf) and buf[0] == MAVLINK1_MAGIC
    return mavlink1 and target == (0, 0)


class MavConnection:
    """A MAVLink 2 link (pymavlink underneath) with counters, optional signing and tlog.

    Parameters
    ----------
    url : str
        See :func:`parse_url`.
    source_system, source_component : int
        Our own ids in every message sent (the flyer defaults to 255/191, the
        simulated PX4 vehicle uses 1/1).
    signing_key : bytes, optional
        32-byte secret: outgoing messages are signed, incoming ones checked.
    allow_unsigned : bool
        With a signing key, still accept every unsigned incoming message (an
        incorrectly signed one never is).
    accept_unsigned_ids : iterable of int
        With a signing key, message ids accepted unsigned on purpose (the spec
        allows e.g. RADIO_STATUS); none by default.
    lock_peer : bool
        udpin only: lock the peer to the first (signed, on a signed link)
        autopilot HEARTBEAT's address; send nothing before (see the module docstring).
    lock_system : int, optional
        With ``lock_peer``, lock only to a heartbeat from this system id.
    tlog : path, optional
        Write a telemetry log of both directions (signed frames are logged without
        their signature block, as the signing spec's "Logging" section asks).
    on_warning : callable(text), optional
        Told once when the tlog cannot be written any more (a full disk).

    Attributes
    ----------
    mav : pymavlink MAVLink object; ``conn.mav.<message>_send(...)`` and
        ``conn.mav.<message>_encode(...)`` build and send messages.
    stats : :class:`LinkStats`
    listeners : list of callables, each called with every valid received message.
    verifier : :class:`~gameflight.link.signing.SignatureVerifier` or None (no key)
    peer : (host, port) of the locked peer, or None (not locked, or no locking)
    """

    def __init__(
        self,
        url: str,
        *,
        source_system: int = 255,
        source_component: int = px4.MAV_COMP_ID_ONBOARD_COMPUTER,
        signing_key: bytes | None = None,
        allow_unsigned: bool = False,
        accept_unsigned_ids: Iterable[int] = (),
        lock_peer: bool = False,
        lock_system: int | None = None,
        tlog: str | os.PathLike | None = None,
        on_warning: Callable[[str], None] | None = None,
    ):
        self.on_warning = on_warning
        self.endpoint = check_url(url)
        if lock_peer and self.endpoint.scheme != "udpin":
            raise LinkError(f"lock_peer applies to udpin links only, not {self.endpoint}")
        self.url = str(url)
        self._mavutil = mavlink_module()
        try:
            if self.endpoint.scheme == "serial":
                self._master = self._mavutil.mavlink_connection(
                    self.endpoint.device,
                    baud=self.endpoint.baud,
                    source_system=source_system,
                    source_component=source_component,
                )
            elif self.endpoint.scheme == "udpin":
                sock = _bind_exclusive(self.endpoint)
                # pymavlink's udpin binds with SO_REUSEADDR: let it bind a throw-away port, then give it ours
                self._master = self._mavutil.mavlink_connection(
                    f"udpin:{self.endpoint.host}:0", source_system=source_system, source_component=source_component
                )
                self._master.port.close()
                self._master.port = sock
                self._master.fd = sock.fileno()
            else:
                self._master = self._mavutil.mavlink_connection(
                    self.endpoint.pymavlink_device, source_system=source_system, source_component=source_component
                )
        except LinkError:
            raise
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open {self.endpoint}: {exc}") from exc
        self.mav = self._master.mav
        self.mav.robust_parsing = True
        #: UDP: each datagram is parsed on its own (a MAVLink frame never spans two datagrams)
        self._datagrams = self.endpoint.scheme in ("udpin", "udpout")
        self._parsed: deque = deque()
        #: the kernel stamps each UDP datagram as it enters the socket (link/arrival.py); False: stamped when read
        self.kernel_timestamps = self._datagrams and enable_kernel_timestamps(self._master.port)
        #: arrival (CLOCK_REALTIME s, the kernel's stamp) of the datagram of the message recv returned last; None
        #: when unknown (no kernel stamps, a stream transport)
        self.last_arrival_wall_s: float | None = None
        self.stats = LinkStats()
        self.listeners: list[Callable[[Any], None]] = []
        self._tlog = None
        self._tlog_flushed = 0.0
        self.verifier: SignatureVerifier | None = None
        self._sig_failed = False
        self._allow_unsigned = False
        self._lock_peer = bool(lock_peer)
        self._lock_system = lock_system
        self.peer: tuple[str, int] | None = None
        self._msg_addr: tuple[str, int] | None = None
        self._held = False
        self.mav.set_send_callback(self._on_sent)
        if self._datagrams:
            self._master_write = self._master.write
            self._master.write = self._write  # pymavlink's MAVLink.send calls file.write
        if signing_key is not None:
            self.setup_signing(signing_key, allow_unsigned=allow_unsigned, accept_unsigned_ids=accept_unsigned_ids)
        if tlog is not None:
            self.open_tlog(tlog)

    # --- plumbing -------------------------------------------------------------------
    @property
    def mavlink(self):
        """The generated MAVLink 2 dialect module (message classes, enums)."""
        return self._mavutil.mavlink

    @property
    def local_port(self) -> int | None:
        """The local UDP/TCP port (useful after binding port 0), or None."""
        sock = getattr(self._master, "port", None) or getattr(self._master, "listen", None)
        try:
            return int(sock.getsockname()[1])
        except Exception:
            return None

    def fileno(self) -> int | None:
        """The file descriptor to ``select`` on (None when there is none)."""
        return getattr(self._master, "fd", None)

    def setup_signing(
        self,
        key: bytes,
        *,
        allow_unsigned: bool = False,
        accept_unsigned_ids: Iterable[int] = (),
        link_id: int = 0,
        initial_timestamp: int | None = None,
    ) -> None:
        """Sign outgoing messages with a 32-byte key; verify incoming ones with :class:`SignatureVerifier`.

        Unsigned input is dropped (counted in ``stats.signing["UNSIGNED"]``) unless
        ``allow_unsigned`` or its id is in ``accept_unsigned_ids``; incorrectly
        signed input always is. ``initial_timestamp`` (10 us ticks since 2015,
        default now) lets a caller start from a persisted timestamp, as the spec
        asks. A new key starts new streams.
        """
        key = bytes(key)
        if len(key) != 32:
            raise LinkError(f"a MAVLink 2 signing key has 32 bytes, got {len(key)}")
        self._master.setup_signing(
            key,
            sign_outgoing=True,
            allow_unsigned_callback=self._unsigned_callback,
            link_id=link_id,
            initial_timestamp=initial_timestamp,
        )
        self._allow_unsigned = bool(allow_unsigned)
        self.verifier = SignatureVerifier(key, clock=self.mav.signing, accept_unsigned=accept_unsigned_ids)
        self.verifier.counts = self.stats.signing  # one counter over every key this link had
        self._sig_failed = False
        # replaces pymavlink's MAVLink.check_signature (timestamp stored before the comparison) on this object only
        self.mav.check_signature = self._check_signature

    def _check_signature(self, msgbuf, _src_system: int, _src_component: int) -> bool:
        """pymavlink's hook for a signed frame (after its CRC check): the verifier decides."""
        ok = self.verifier.check(bytes(msgbuf)) is Verdict.ACCEPTED
        self._sig_failed = not ok
        return ok

    def _unsigned_callback(self, _mav, msg_id: int) -> bool:
        """pymavlink asks this for an unsigned frame, and for a signed one whose check failed (always refused here)."""
        if self._sig_failed:
            self._sig_failed = False
            return False
        if self.verifier is None:
            return False
        if self._allow_unsigned or msg_id in self.verifier.accept_unsigned:
            self.stats.signing[Verdict.ACCEPTED_UNSIGNED.name] += 1
            return True
        self.stats.signing[Verdict.UNSIGNED.name] += 1
        return False

    def open_tlog(self, path: str | os.PathLike) -> None:
        """Start a telemetry log of both directions (flushed at least every second and on close).

        The file is created exclusively, never through a symbolic link (an existing regular file is
        replaced; :func:`gameflight.link.logfile.create_log`, :class:`InputError` otherwise). A write
        that fails later (a full disk) is counted in ``stats.tlog_errors``, reported once through
        ``on_warning`` and ends the tlog, never the link.
        """
        self.close_tlog()
        fh = create_log(path, binary=True, replace=True)
        self._tlog = LogSink(fh, f"the telemetry log {path}", self._on_tlog_warning)
        self._tlog_flushed = time.monotonic()

    def _on_tlog_warning(self, text: str) -> None:
        if self.on_warning is not None:
            self.on_warning(text)

    def close_tlog(self) -> None:
        if self._tlog is not None:
            self._tlog.close()
            self.stats.tlog_errors = self._tlog.errors
            self._tlog = None

    def _unsigned_copy(self, msg, buf: bytes) -> bytes:
        """A signed frame as the spec's "Logging" section wants it in a log: signature block removed, flag cleared.

        The incompat flags are covered by the CRC, so the CRC is recomputed (with the
        message's CRC_EXTRA). Logs then hold no signature material to attack offline or
        to replay into a vehicle.
        """
        frame = bytearray(buf[:-SIGNATURE_BLOCK_LEN])
        frame[2] &= ~MAVLINK_IFLAG_SIGNED & 0xFF
        crc = self.mavlink.x25crc(bytes(frame[1:-2]))
        crc.accumulate(struct.pack("B", msg.crc_extra))
        frame[-2:] = struct.pack("<H", crc.crc)
        return bytes(frame)

    def _log(self, msg) -> None:
        if self._tlog is None:
            return
        buf = msg.get_msgbuf()
        if buf:
            buf = bytes(buf)
            if is_signed_v2(buf) and len(buf) > SIGNATURE_BLOCK_LEN + 12:
                buf = self._unsigned_copy(msg, buf)
            self._tlog.write(_tlog_stamp() + buf)
        now = time.monotonic()
        if now - self._tlog_flushed >= 1.0:
            self._tlog.flush()
            self._tlog_flushed = now
        self.stats.tlog_errors = self._tlog.errors

    def _write(self, buf) -> None:
        """The datagram writer pymavlink calls: holds every frame while a locked link has no peer yet."""
        if self._lock_peer and self.peer is None:
            self._held = True
            return
        self._master_write(buf)

    def _on_sent(self, msg) -> None:
        if self._held:
            self._held = False
            self.stats.held += 1
            return
        self.stats.sent += 1
        self._log(msg)

    def _is_lock_heartbeat(self, msg) -> bool:
        """The heartbeat a locked link locks to: an autopilot component's, signed on a signed link."""
        if msg.get_type() != "HEARTBEAT" or msg.get_srcComponent() != px4.MAV_COMP_ID_AUTOPILOT1:
            return False
        if msg.autopilot == px4.MAV_AUTOPILOT_INVALID:
            return False
        if self._lock_system is not None and msg.get_srcSystem() != self._lock_system:
            return False
        return self.verifier is None or bool(msg.get_signed())

    def _lock_to(self, addr: tuple[str, int]) -> None:
        self.peer = addr
        self._master.clients = {addr}
        self._master.clients_last_alive = {addr: time.time()}

    def udp_route(self) -> tuple[socket.socket, tuple[str, int]] | None:
        """A UDP link's socket and the one address it talks to (udpin: the locked peer; udpout: its destination),
        for a relay that moves datagrams without parsing them; None for other links or an unlocked udpin."""
        if not self._datagrams:
            return None
        if self.endpoint.scheme == "udpout":
            return self._master.port, self._master.destination_addr
        if self._lock_peer and self.peer is not None:
            return self._master.port, self.peer
        return None

    # --- sending ---------------------------------------------------------------------
    def send_raw(self, data: bytes) -> None:
        """Send bytes that are already MAVLink frames (another program's, e.g. MAVSDK's behind a gate) as they
        are: a locked udpin link sends them to its peer only, and nothing before it is locked (``stats.held``)."""
        if self._lock_peer and self.peer is None:
            self.stats.held += 1
            return
        self._master_write(data) if self._datagrams else self._master.write(data)
        self.stats.sent += 1

    def send(self, msg) -> None:
        """Send one pymavlink message object (from ``conn.mav.<name>_encode(...)``)."""
        self.mav.send(msg)

    def send_heartbeat(
        self, type_: int = px4.MAV_TYPE_ONBOARD_CONTROLLER, autopilot: int = px4.MAV_AUTOPILOT_INVALID
    ) -> None:
        """Our own HEARTBEAT (a companion computer by default)."""
        self.mav.heartbeat_send(type_, autopilot, 0, 0, px4.MAV_STATE_ACTIVE)

    def command_long_send(
        self, target_system: int, target_component: int, command: int, *params: float, confirmation: int = 0
    ) -> None:
        """Send a COMMAND_LONG with up to seven params (missing ones are 0)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        if len(p) != 7:
            raise ValueError("COMMAND_LONG takes at most seven params")
        self.mav.command_long_send(target_system, target_component, command, confirmation, *p)

    def command_long(
        self,
        target_system: int,
        target_component: int,
        command: int,
        *params: float,
        timeout: float = 1.0,
        retries: int = 3,
    ) -> int:
        """Send a COMMAND_LONG and wait for its COMMAND_ACK; return the MAV_RESULT.

        Other messages that arrive meanwhile go to the listeners as usual.
        Retries with an increasing ``confirmation`` like MAVSDK; raises
        :class:`LinkError` when no ACK came after ``retries`` tries of
        ``timeout`` seconds each.
        """
        for attempt in range(max(1, retries)):
            self.command_long_send(target_system, target_component, command, *params, confirmation=attempt)
            ack = self.recv_match("COMMAND_ACK", timeout=timeout, condition=lambda m: self._ack_for_us(m, command))
            if ack is not None:
                return int(ack.result)
        raise LinkError(f"no COMMAND_ACK for command {command} after {retries} tries of {timeout:g} s")

    def _ack_for_us(self, msg, command: int) -> bool:
        """A COMMAND_ACK for ``command`` addressed to this connection's ids (:func:`ack_addressed_to`)."""
        return msg.command == command and ack_addressed_to(msg, (self.mav.srcSystem, self.mav.srcComponent))

    # --- receiving -------------------------------------------------------------------
    def recv(self, timeout: float = 0.0):
        """The next valid message, waiting up to ``timeout`` s; None if none came.

        BAD_DATA, messages with rejected signatures and unknown message ids
        (whose CRC cannot be checked) are counted in ``stats.bad`` and skipped.
        """
        deadline = time.monotonic() + max(0.0, timeout)
        while True:
            try:
                msg = self._recv_datagram() if self._datagrams else self._master.recv_msg()
            except OSError as exc:
                raise LinkError(f"link {self.endpoint} failed: {exc}") from exc
            except Exception:  # pymavlink's MAVError: a rejected signature, a bad CRC (bytes consumed)
                self.stats.bad += 1
                if time.monotonic() > deadline:
                    return None
                continue
            if msg is not None:
                mtype = msg.get_type()
                if mtype == "BAD_DATA" or mtype.startswith("UNKNOWN_"):
                    # an id this dialect does not know has no CRC_EXTRA: its checksum cannot be checked
                    # (PX4 drops it too)
                    self.stats.bad += 1
                    continue
                if (
                    self._lock_peer
                    and self.peer is None
                    and self._msg_addr is not None
                    and self._is_lock_heartbeat(msg)
                ):
                    self._lock_to(self._msg_addr)
                self.stats.received += 1
                self.stats.by_type[mtype] = self.stats.by_type.get(mtype, 0) + 1
                self._log(msg)
                for listener in self.listeners:
                    listener(msg)
                return msg
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._master.select(remaining)

    def _reset_parser(self) -> None:
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = self.mavlink.HEADER_LEN_V1 + 2

    def _recv_datagram(self):
        """The next message of a UDP link, each datagram parsed on its own.

        pymavlink's parser is a byte stream: a frame cut short in one datagram
        (a truncated or corrupt packet) would wait for the bytes of the next
        datagram and swallow a good frame with them. Over UDP a frame never
        spans two datagrams, so the parser starts empty at every datagram and
        what is left of a cut frame is dropped (counted in ``stats.bad``).
        """
        while self._parsed:
            msg, addr, stamp = self._parsed.popleft()
            if self.peer is not None and addr != self.peer:
                self.stats.foreign += 1  # parsed before the lock, from another address
                continue
            self._msg_addr = addr
            self.last_arrival_wall_s = stamp
            return msg
        master = self._master
        for _ in range(10_000):
            try:
                data, addr, stamp = recv_stamped(master.port, 65535)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                    return None
                raise
            if self._lock_peer and self.peer is not None and addr != self.peer:
                self.stats.foreign += 1  # dropped before parsing
                continue
            break
        else:
            return None
        if not data:
            return None
        if master.udp_server and not self._lock_peer:  # pymavlink's udpin: every sender becomes a peer
            master.clients.add(addr)
            master.clients_last_alive[addr] = time.time()
        elif master.broadcast:
            master.last_address = addr
        if master.first_byte:
            master.auto_mavlink_version(data)
        self._reset_parser()
        try:
            msgs = self.mav.parse_buffer(data) or []
        finally:
            if self.mav.buf_len() > 0:
                self.stats.bad += 1  # the rest of a frame cut short
            self._reset_parser()
        for m in msgs:
            master.post_message(m)
        self._parsed.extend((m, addr, stamp) for m in msgs)
        if not self._parsed:
            return None
        msg, self._msg_addr, self.last_arrival_wall_s = self._parsed.popleft()
        return msg

    def drain(self, limit: int = 10_000) -> list:
        """Every message available now, without waiting (at most ``limit``)."""
        out = []
        for _ in range(limit):
            msg = self.recv(0.0)
            if msg is None:
                break
            out.append(msg)
        return out

    def recv_match(
        self,
        types: str | Iterable[str] | None = None,
        *,
        timeout: float = 1.0,
        condition: Callable[[Any], bool] | None = None,
    ):
        """The first message of one of ``types`` (and satisfying ``condition``) within ``timeout`` s, else None.

        The deadline holds however much else arrives: a vehicle streaming telemetry faster than it is read (a
        loaded machine, a flood) no longer keeps this waiting past ``timeout`` (issue 22 item 8: fly hung
        after its "no autopilot" error until SIGINT).
        """
        wanted = {types} if isinstance(types, str) else (set(types) if types is not None else None)
        deadline = time.monotonic() + max(0.0, timeout)
        while True:
            remaining = deadline - time.monotonic()
            msg = self.recv(max(0.0, remaining))
            if msg is not None:
                if (wanted is None or msg.get_type() in wanted) and (condition is None or condition(msg)):
                    return msg
                if time.monotonic() >= deadline:
                    return None
                continue
            if remaining <= 0:
                return None

    def wait_heartbeat(
        self, timeout: float = 5.0, *, component: int | None = px4.MAV_COMP_ID_AUTOPILOT1, autopilot_only: bool = True
    ):
        """Wait for an autopilot's HEARTBEAT; raise :class:`LinkError` after ``timeout`` s.

        ``autopilot_only`` skips heartbeats whose autopilot is MAV_AUTOPILOT_INVALID
        (ground stations, companions). The returned message's source ids are
        the target ids to use.
        """

        def ok(m) -> bool:
            if component is not None and m.get_srcComponent() != component:
                return False
            return not (autopilot_only and m.autopilot == px4.MAV_AUTOPILOT_INVALID)

        hb = self.recv_match("HEARTBEAT", timeout=timeout, condition=ok)
        if hb is None:
            raise LinkError(f"no autopilot heartbeat on {self.endpoint} within {timeout:g} s")
        return hb

    # --- lifetime --------------------------------------------------------------------
    def close(self) -> None:
        self.close_tlog()
        try:
            self._master.close()
        except Exception:
            pass

    def __enter__(self) -> MavConnection:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_connection(url: str, **kwargs) -> MavConnection:
    """Open a :class:`MavConnection` (see its parameters)."""
    return MavConnection(url, **kwargs)
