"""When a datagram arrived: the kernel's receive timestamp (SO_TIMESTAMPNS), not the instant it was read.

A flyer that was stopped (SIGSTOP, a swap storm, a starved core) finds the
telemetry of the whole pause waiting in its socket. Stamped when read, those
poses look fresh (their age in the CSV: a few ms), and the controller steers
from data that is as old as the pause. With ``SO_TIMESTAMPNS`` set on the
socket, Linux attaches the time each datagram entered the socket
(``SCM_TIMESTAMPNS``, a ``struct timespec`` of CLOCK_REALTIME) as ancillary
data of ``recvmsg``; :func:`arrival_monotonic` turns it into the monotonic
clock the flight runs on (its age is measured now, on the wall clock, and
taken off the monotonic now).

Linux turns arrival stamping on for the whole stack through deferred work when
the first socket asks; until it has run (milliseconds, later on a loaded
machine) a datagram is stamped when read, as without the option. A flyer's
socket is opened seconds before the switch, so its flight is stamped.

Linux only (``SO_TIMESTAMPNS`` is 35 there, on every architecture Python runs
on); elsewhere :func:`enable_kernel_timestamps` returns False and
:func:`recv_stamped` gives ``None`` as the stamp: the caller stamps at read.
"""

from __future__ import annotations

import socket
import struct
import sys
import time

__all__ = ["SO_TIMESTAMPNS", "enable_kernel_timestamps", "recv_stamped", "arrival_monotonic", "MAX_AGE_S"]

#: Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS; asm-generic/socket.h); Python's socket module does not export it
SO_TIMESTAMPNS = 35
#: struct timespec on the 64-bit Linux ABIs: tv_sec, tv_nsec as two longs
_TIMESPEC = struct.Struct("@ll")
_ANC_SIZE = socket.CMSG_SPACE(_TIMESPEC.size) if hasattr(socket, "CMSG_SPACE") else 0
#: an age beyond this is not believed (a wall-clock step): the datagram is stamped when read
MAX_AGE_S = 60.0


def enable_kernel_timestamps(sock: socket.socket) -> bool:
    """Ask the kernel to stamp every datagram ``sock`` receives; True if it will."""
    if not sys.platform.startswith("linux") or _ANC_SIZE == 0:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def recv_stamped(sock: socket.socket, bufsize: int = 65535) -> tuple[bytes, object, float | None]:
    """One datagram: ``(data, address, arrival wall time in s or None)``; raises what ``recvfrom`` raises."""
    if _ANC_SIZE == 0:
        data, addr = sock.recvfrom(bufsize)
        return data, addr, None
    data, ancdata, _flags, addr = sock.recvmsg(bufsize, _ANC_SIZE)
    for level, kind, payload in ancdata:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack_from(payload)
            return data, addr, sec + nsec * 1e-9
    return data, addr, None


def arrival_monotonic(wall_s: float | None, now_monotonic: float | None = None, now_wall: float | None = None) -> float:
    """The monotonic instant of a datagram that arrived at ``wall_s`` (CLOCK_REALTIME, s).

    ``now - age``, the age measured on the wall clock and bounded to [0, :data:`MAX_AGE_S`] (a negative
    age or a huge one is a wall-clock step, not a real delay: the datagram is then taken as arrived now).
    ``None`` (no kernel stamp) is the monotonic now.
    """
    mono = time.monotonic() if now_monotonic is None else float(now_monotonic)
    if wall_s is None:
        return mono
    age = (time.time() if now_wall is None else float(now_wall)) - float(wall_s)
    if not 0.0 < age <= MAX_AGE_S:
        return mono
    return mono - age
