"""The plausibility gate of the udp and mavlink pose sources (docs/safety.md)."""

from __future__ import annotations

import numpy as np

__all__ = ["PoseGate"]


class PoseGate:
    """Plausibility of a new pose against the last accepted one (udp and mavlink sources; docs/safety.md).

    Refused, with the reason counted as a drop:

    - ``clock jump``: the sender's clock advanced more than ``max_clock_lead_s``
      beyond ours since the last accepted pose. Without this, one packet
      stamped far in the future makes every later one "out of order" and
      blinds the source until the pose timeout ends the flight. A lead that
      persists for more than ``RESYNC_AFTER`` packets in a row is taken as a
      real gap (a stale burst read after a stall, a restarted sender) and the
      gate re-anchors on it (counted in ``resyncs``);
    - ``position jump``: farther from the last accepted position than
      ``max_speed_m_s * dt + slack_m`` (dt: arrival time since it), a pose no
      multicopter can have reached. The gate widens with dt, so after a real
      jump (a mocap re-labelling) poses are accepted again once it is
      physically possible, and the distance limit decides.

    Parameters
    ----------
    max_speed_m_s : float, m/s
    slack_m : float, m
    max_clock_lead_s : float, s
    """

    #: consecutive "clock jump" refusals after which the gate re-anchors on the sender's new clock
    RESYNC_AFTER = 3

    def __init__(self, max_speed_m_s: float = 20.0, slack_m: float = 0.5, max_clock_lead_s: float = 0.5):
        self.max_speed_m_s, self.slack_m, self.max_clock_lead_s = (
            float(max_speed_m_s),
            float(slack_m),
            float(max_clock_lead_s),
        )
        self._last: tuple[float, float | None, np.ndarray] | None = None
        self._clock_jumps = 0  #: consecutive refusals for a clock jump
        self._candidate: tuple | None = (
            None  #: (clock offset, arrival, position, count) of the leading packets in a row
        )
        self.resyncs = 0  #: times the gate re-anchored on a persistent clock lead

    def check(self, t_recv: float, t_source: float | None, p: np.ndarray) -> str | None:
        """The reason to refuse a pose (arrival ``t_recv`` s, sender time ``t_source`` s, position m), or None."""
        if self._last is None:
            return None
        t0, s0, p0 = self._last
        dt = max(0.0, t_recv - t0)
        if t_source is not None and s0 is not None and (t_source - s0) - dt > self.max_clock_lead_s:
            # One future-stamped packet is refused; a lead that persists is a real gap in the
            # stream (the flyer read a stale burst after a stall, the sender restarted its clock):
            # re-anchor, or every later pose would be refused until the pose timeout. "Persists"
            # means packets in a row that agree with each other (the same clock offset, positions
            # reachable from one another): stray packets with random stamps (a fuzzer, a spoofer)
            # never add up to a resync. The position is checked against the last accepted pose as always.
            offset = t_source - t_recv
            cand = self._candidate
            agrees = (
                cand is not None
                and abs(offset - cand[0]) <= self.max_clock_lead_s
                and self._reachable(cand[1], cand[2], t_recv, p)
            )
            n = cand[3] + 1 if agrees else 1
            self._candidate = (offset, t_recv, np.array(p, dtype=float), n)
            self._clock_jumps = n
            if n <= self.RESYNC_AFTER:
                return "clock jump"
            self.resyncs += 1
        self._candidate = None
        self._clock_jumps = 0
        if not self._reachable(t0, p0, t_recv, p):
            return "position jump"
        return None

    def _reachable(self, t_a: float, p_a: np.ndarray, t_b: float, p_b: np.ndarray) -> bool:
        """Whether p_b (at arrival t_b) is within max_speed * (t_b - t_a) + slack of p_a."""
        dt = max(0.0, t_b - t_a)
        return float(np.linalg.norm(np.asarray(p_b, dtype=float) - p_a)) <= self.max_speed_m_s * dt + self.slack_m

    def accept(self, t_recv: float, t_source: float | None, p: np.ndarray) -> None:
        self._last = (float(t_recv), t_source, np.array(p, dtype=float))
