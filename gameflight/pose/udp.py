"""Pose packets on a UDP socket as a pose source (``fly.pose: udp://HOST:PORT``).

The packet (its layout, encoding and validation) is :mod:`gameflight.link.pose_wire`;
this module owns the socket, the ordering and plausibility checks and the
velocity estimate of packets that carry none.
"""

from __future__ import annotations

import socket

from gameflight.core.estimation import BodyRateFromAttitude, SavitzkyGolayVelocity
from gameflight.errors import LinkError
from gameflight.link.arrival import arrival_monotonic, enable_kernel_timestamps, recv_stamped
from gameflight.link.pose_wire import PacketError, parse_pose_packet
from gameflight.pose.base import Pose, PoseStats
from gameflight.pose.gate import PoseGate, SourceClock

__all__ = ["UdpPoseSource"]


class UdpPoseSource:
    """Pose packets (docs/pose-feed.md) received on a UDP socket bound to HOST:PORT.

    Packets that fail :func:`parse_pose_packet` or come out of order (a
    sender timestamp not newer than the last accepted one) are dropped and
    counted by reason in ``stats``. Without a velocity in the packet, the
    velocity is ``velocity``'s estimate over the sender's timestamps (default:
    a :class:`SavitzkyGolayVelocity` of window 9, order 2). Body rates: estimated from
    successive attitudes over the sender's timestamps (:class:`BodyRateFromAttitude`).
    """

    feeds_on_link = False

    def __init__(
        self, host: str, port: int, *, velocity: SavitzkyGolayVelocity | None = None, gate: PoseGate | None = None
    ):
        self.name = f"udp://{host}:{port}"
        self.gate = gate
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"cannot listen for poses on {host}:{port}: {exc}") from exc
        self.sock.setblocking(False)
        self.kernel_timestamps = enable_kernel_timestamps(self.sock)
        self.latest: Pose | None = None
        self.stats = PoseStats()
        self._filter = velocity if velocity is not None else SavitzkyGolayVelocity()
        self.clock = SourceClock(strict=True)  #: the sender's stamps: order, clock resets
        self._rates = BodyRateFromAttitude()

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def fileno(self) -> int | None:
        return self.sock.fileno()

    def poll(self) -> Pose | None:
        fresh = None
        while True:
            try:
                data, _addr, wall = recv_stamped(self.sock, 2048)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            t_recv = arrival_monotonic(wall)  # the kernel's arrival stamp: a packet that waited is not fresh
            pose = self.accept(data, t_recv)
            if pose is not None:
                fresh = pose
        return fresh

    def accept(self, data: bytes, t_recv: float) -> Pose | None:
        """Validate one datagram received at ``t_recv``; return the pose or None (counted as a drop)."""
        try:
            pkt = parse_pose_packet(data)
        except PacketError as exc:
            self.stats.drop(exc.reason)
            return None
        t_src = pkt.time_usec * 1e-6
        order = self.clock.check(t_src, t_recv)
        if order == "clock reset":  # the sender's clock went back for good: start over on its new clock
            self._filter.reset()
            self._rates.reset()
            if self.gate is not None:
                self.gate.reset_clock()
        elif order is not None:
            self.stats.drop(order)
            return None
        p, v, q = pkt.to_paper()
        if self.gate is not None:
            reason = self.gate.check(t_recv, t_src, p)
            if reason is not None:
                self.stats.drop(reason)
                return None
            self.gate.accept(t_recv, t_src, p)
        self.clock.accept(t_src)
        measured = v is not None
        if v is None:
            v = self._filter.update(t_src, p)
        omega = self._rates.update(t_src, q)  # over the sender's stamps (causal backward difference)
        pose = Pose(t_recv, p, v, q, t_src, measured, omega)
        self.stats.received += 1
        self.latest = pose
        return pose

    def close(self) -> None:
        self.sock.close()
