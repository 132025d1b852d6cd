"""The MAVSDK gate's relay, run as its own process: the vehicle's UDP socket on one side, MAVSDK on the other.

``fly --backend mavsdk`` holds the vehicle's link itself (:mod:`gameflight.flight.mavsdk_backend`: bound
exclusively, locked to the autopilot that answered); this process moves the datagrams between that socket
and MAVSDK's private loopback socket without parsing them:

- from the vehicle's socket, only datagrams from the vehicle's address (``udpin``: the locked peer), and of
  those only the frames of the target system (cut by their MAVLink 1/2 headers), go to MAVSDK;
- from the private socket, only datagrams from MAVSDK's address (the first that writes to it) go to the
  vehicle's address, and nowhere else.

A process, not a thread: a Python thread handling 200 Hz telemetry contends for the interpreter lock with
fly's 200 Hz loop (measured: the MAVSDK flight then stalled). It ends when its parent is gone, or on SIGTERM.

Run as ``python -m gameflight.link.gate VEHICLE_FD PRIVATE_FD HOST PORT SYSTEM STRICT`` with the two sockets
inherited (``pass_fds``); STRICT 1 drops datagrams from any other address than HOST:PORT.
"""

from __future__ import annotations

import os
import select
import signal
import socket
import sys

from gameflight.link.relay import split_mavlink_frames

__all__ = ["relay_forever", "frame_system"]


def frame_system(frame: bytes) -> int | None:
    """The sender's system id of one MAVLink frame (v2: byte 5, v1: byte 3), None when it is not a frame."""
    if len(frame) >= 10 and frame[0] == 0xFD:
        return frame[5]
    if len(frame) >= 6 and frame[0] == 0xFE:
        return frame[3]
    return None


def relay_forever(vehicle: socket.socket, private: socket.socket, peer, system: int, strict: bool, parent: int):
    """Relay until the parent process is gone (see the module docstring)."""
    mavsdk = None
    vehicle.setblocking(False)
    private.setblocking(False)
    while os.getppid() == parent:
        readable, _, _ = select.select([vehicle, private], [], [], 0.5)
        if vehicle in readable:
            for _ in range(4096):
                try:
                    data, addr = vehicle.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    continue
                if strict and addr != peer:
                    continue
                kept = [f for mid, f in split_mavlink_frames(data) if mid is not None and frame_system(f) == system]
                if kept and mavsdk is not None:
                    try:
                        private.sendto(b"".join(kept), mavsdk)
                    except OSError:
                        pass
        if private in readable:
            for _ in range(4096):
                try:
                    data, addr = private.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    continue
                if mavsdk is None:
                    mavsdk = addr  # MAVSDK's udpout writes first (its heartbeat)
                if addr != mavsdk:
                    continue
                try:
                    vehicle.sendto(data, peer)
                except OSError:
                    pass


def main(argv: list[str]) -> int:
    vfd, pfd, host, port, system, strict = argv
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # fly's Ctrl-C is fly's: the gate ends with its parent
    vehicle = socket.socket(fileno=int(vfd))
    private = socket.socket(fileno=int(pfd))
    relay_forever(vehicle, private, (host, int(port)), int(system), strict == "1", os.getppid())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
