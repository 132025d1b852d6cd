"""Motion capture as a pose source (``fly.pose: mocap:TYPE://HOST``), through the ``motioncapture`` package.

``motioncapture`` is a compiled extension (the vendors' SDKs): it is imported
only when a source is opened.
"""

from __future__ import annotations

import socket
import threading
import time

import numpy as np

from gameflight import frames
from gameflight.core.estimation import BodyRateFromAttitude, SavitzkyGolayVelocity
from gameflight.errors import InputError, LinkError
from gameflight.link.pose_wire import is_unit_quaternion
from gameflight.pose.base import Pose, PoseStats

__all__ = ["MocapPoseSource", "MOCAP_KINDS"]

#: the systems ``motioncapture.connect`` knows (``mock``: its simulated one, for tests)
MOCAP_KINDS = (
    "vicon",
    "optitrack",
    "optitrack_closed_source",
    "qualisys",
    "vrpn",
    "motionanalysis",
    "nokov",
    "fzmotion",
    "mock",
)


class MocapPoseSource:
    """A motion-capture system through the ``motioncapture`` package.

    ``motioncapture.connect(kind, cfg)`` with ``cfg = {"hostname": host}``
    (``mock`` takes its own keys, e.g. ``rigid_bodies`` and ``frequency``).
    A reader thread waits for frames and stamps them on arrival (the package
    exposes no timestamps); a socket pair wakes the flight loop. The mocap
    world is taken as ENU with bodies FLU (``frame="enu"``, the usual z-up
    set-up) or as NED/FRD (``frame="ned"``). Velocity: ``velocity``'s estimate
    over the arrival stamps (default: a :class:`SavitzkyGolayVelocity` of
    window 9, order 2). Body rates: estimated from successive attitudes over the
    arrival stamps (:class:`BodyRateFromAttitude`).
    """

    feeds_on_link = False

    KINDS = MOCAP_KINDS

    def __init__(
        self,
        kind: str,
        cfg: dict[str, str],
        rigid_body: str | None = None,
        frame: str = "enu",
        *,
        velocity: SavitzkyGolayVelocity | None = None,
    ):
        if kind not in self.KINDS:
            raise InputError(f"mocap type {kind!r} is not one of {', '.join(self.KINDS)}")
        if frame not in ("enu", "ned"):
            raise InputError(f"mocap frame must be enu or ned, not {frame!r}")
        self.name = f"mocap:{kind}"
        self.kind, self.frame, self.rigid_body = kind, frame, rigid_body
        self.latest: Pose | None = None
        self.stats = PoseStats()
        self._filter = velocity if velocity is not None else SavitzkyGolayVelocity()
        self._lock = threading.Lock()
        self._rates = BodyRateFromAttitude()
        self._pending: Pose | None = None
        self._stop = threading.Event()
        self._error: str | None = None
        self._rx, self._tx = socket.socketpair()
        self._rx.setblocking(False)
        self._tx.setblocking(False)
        import motioncapture  # lazily: a compiled extension

        try:
            self._mc = motioncapture.connect(kind, {k: str(v) for k, v in cfg.items()})
        except Exception as exc:  # the binding raises RuntimeError with the SDK's message
            self._rx.close()
            self._tx.close()
            raise LinkError(f"cannot connect to the {kind} motion-capture system: {exc}") from exc
        self._thread = threading.Thread(target=self._run, name=f"mocap-{kind}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._mc.waitForNextFrame()
                bodies = self._mc.rigidBodies
            except Exception as exc:  # pragma: no cover - depends on the SDK
                self._error = str(exc)
                break
            t_recv = time.monotonic()
            body = self._pick(bodies)
            if body is None:
                with self._lock:
                    self.stats.drop("rigid body not seen")
                continue
            rot = body.rotation
            p = np.array(body.position, dtype=float)
            q = np.array([rot.w, rot.x, rot.y, rot.z], dtype=float)
            if not (np.all(np.isfinite(p)) and is_unit_quaternion(q)):
                with self._lock:
                    self.stats.drop("not finite")  # an occluded body is reported as NaN by some SDKs
                continue
            q = q / np.linalg.norm(q)
            if self.frame == "ned":
                p, q = frames.ned_to_enu(p), frames.q_ned_frd_to_enu_flu(q)
            with self._lock:
                v = self._filter.update(t_recv, p)
                omega = self._rates.update(t_recv, q)
                pose = Pose(t_recv, p, v, q, None, False, omega)
                self._pending = pose
                self.stats.received += 1
            try:
                self._tx.send(b"\x01")
            except OSError:
                pass

    def _pick(self, bodies):
        if self.rigid_body is not None:
            return bodies.get(self.rigid_body)
        if not bodies:
            return None
        return bodies[sorted(bodies)[0]]

    def fileno(self) -> int | None:
        return self._rx.fileno()

    def poll(self) -> Pose | None:
        try:
            while self._rx.recv(4096):
                pass
        except (BlockingIOError, InterruptedError, OSError):
            pass
        if self._error is not None:
            raise LinkError(f"motion-capture stream failed: {self._error}")
        with self._lock:
            fresh, self._pending = self._pending, None
        if fresh is not None:
            self.latest = fresh
        return fresh

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self._rx.close()
        self._tx.close()
