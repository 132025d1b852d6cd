"""The plausibility gate of the udp and mavlink pose sources (docs/safety.md)."""

from __future__ import annotations

import numpy as np

__all__ = ["PoseGate", "SourceClock"]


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

    def reset_clock(self) -> None:
        """The sender's clock was reset (:class:`SourceClock`): forget its old stamp; the position check stays."""
        if self._last is not None:
            self._last = (self._last[0], None, self._last[2])
        self._candidate = None
        self._clock_jumps = 0


class SourceClock:
    """The order of a pose source's sender stamps, with a clock reset told from a reordered packet.

    A stamp not newer than the last accepted one (``strict``; else older) is "out of order" and dropped, as a
    reordered datagram is. But a sender whose clock went back (a restarted mocap server, an autopilot that
    rebooted: ``time_boot_ms`` from 0) sends only such stamps from then on, and every pose was dropped until the
    pose timeout (480 of 480, issue 22 item 9). A jump back by more than :attr:`RESET_BACK_S` that persists for
    :attr:`RESET_AFTER` packets in a row agreeing with each other (the same offset to our clock, within
    :attr:`RESET_AGREE_S`) is a reset: the clock re-anchors on the new stamps (``resets`` counts it; the caller
    restarts what it derived from the old stamps). A stray old packet, or random stamps, never add up to one.
    """

    #: a jump back by more than this, s, may be a clock reset (a reordered datagram is older by milliseconds)
    RESET_BACK_S = 1.0
    #: packets in a row on the new clock after which it is taken
    RESET_AFTER = 3
    #: how well the packets of a reset must agree on their offset to our clock, s
    RESET_AGREE_S = 0.5

    def __init__(self, *, strict: bool):
        self.strict = strict
        self.last: float | None = None  #: the newest accepted sender stamp, s
        self.resets = 0
        self._candidate: tuple[float, int] | None = None  #: (offset to our clock, packets in a row)

    def check(self, t_source: float, t_recv: float) -> str | None:
        """None when ``t_source`` (s, sender's) may be used (then :meth:`accept` it), else the drop reason;
        ``"clock reset"`` when it re-anchors (the caller restarts its estimates, then accepts)."""
        last = self.last
        if last is None or t_source > last or (not self.strict and t_source == last):
            self._candidate = None
            return None
        if last - t_source <= self.RESET_BACK_S:
            return "out of order"
        offset = t_source - t_recv
        cand = self._candidate
        n = cand[1] + 1 if cand is not None and abs(offset - cand[0]) <= self.RESET_AGREE_S else 1
        self._candidate = (offset, n)
        if n < self.RESET_AFTER:
            return "out of order"
        self._candidate = None
        self.resets += 1
        self.last = None
        return "clock reset"

    def accept(self, t_source: float) -> None:
        self.last = float(t_source)
