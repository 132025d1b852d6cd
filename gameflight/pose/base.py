"""What every pose source gives and shares: :class:`Pose`, :class:`PoseStats`, the :class:`PoseSource` interface.

A source offers:

- ``fileno()``: a file descriptor that becomes readable when data arrives
  (the flight loop waits on it with ``select``), or ``None``;
- ``poll()``: read everything pending without blocking, return the newest
  :class:`Pose` or ``None`` if nothing new arrived;
- ``latest``: the newest pose so far; ``stats``: counters (received, dropped
  by reason);
- ``feeds_on_link``: True when the flight loop must hand it the
  autopilot's MAVLink messages (``message_types()`` and ``feed(msg, t_recv)``)
  rather than it reading a transport of its own;
- ``close()``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

__all__ = ["Pose", "PoseStats", "PoseSource"]


@dataclass(frozen=True)
class Pose:
    """A pose in the paper's frames, stamped on arrival."""

    t: float  #: ``time.monotonic()`` when the sample was read (s)
    p: np.ndarray  #: position, world ENU, m, shape (3,)
    v: np.ndarray  #: velocity, world ENU, m/s, shape (3,) (measured or estimated)
    q: np.ndarray  #: attitude body FLU -> world ENU, [w, x, y, z], shape (4,)
    t_source: float | None = None  #: the sender's own timestamp (s), when it gives one
    velocity_measured: bool = False  #: False when v comes from the Savitzky-Golay estimate
    #: body rates, rad/s, body FLU, shape (3,): the autopilot's (ATTITUDE_QUATERNION, ODOMETRY) or, for a
    #: udp or mocap pose, estimated from successive attitudes (core.estimation.BodyRateFromAttitude); None: unknown
    omega_flu: np.ndarray | None = None

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(self.p)) and np.all(np.isfinite(self.v)) and np.all(np.isfinite(self.q)))


@dataclass
class PoseStats:
    """Counters of a pose source."""

    received: int = 0  #: samples accepted
    dropped: dict[str, int] = field(default_factory=dict)  #: rejected samples, by reason

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


class PoseSource(Protocol):
    """What the flight loop needs of a pose source (see module docstring)."""

    latest: Pose | None
    stats: PoseStats
    #: human-readable name for logs and the dashboard
    name: str
    #: True: fed by the flight loop with the autopilot's MAVLink messages (the loop asks for their rate and
    #: does not forward this pose back as ODOMETRY); False: it reads its own socket or thread
    feeds_on_link: bool

    def fileno(self) -> int | None: ...

    def poll(self) -> Pose | None: ...

    def close(self) -> None: ...
