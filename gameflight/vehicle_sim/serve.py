"""The simulated vehicle in real time on a MAVLink 2 socket: :func:`serve`. No printing.

The clock is ``time.monotonic()`` from the start (the vehicle's boot). The
loop sleeps in the connection's ``recv`` until the next stream or control
tick is due, answers every message at once, and reports events through
``on_event(t, text)`` and, every ``status_period_s``, the vehicle through
``on_status(vehicle, now)``.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gameflight.config.vehicle_sim import VehicleSimOptions
from gameflight.link.connection import MavConnection
from gameflight.link.signing_state import SigningStateKeeper
from gameflight.vehicle_sim.dialect import SimDialect
from gameflight.vehicle_sim.px4 import PX4
from gameflight.vehicle_sim.vehicle import SimulatedVehicle, build_vehicle_sim

__all__ = ["ServeSummary", "serve"]


@dataclass
class ServeSummary:
    """What a :func:`serve` run did."""

    duration_s: float
    received: int
    sent: int
    setpoints: int
    setpoints_rejected: int
    commands: int
    final_mode: str
    armed: bool
    final_position_enu: tuple[float, float, float]
    stopped_by: str  #: "duration", "signal" or "stop"
    max_loop_lag_ms: float  #: worst lateness of a wakeup against its deadline
    bad: int = 0  #: datagrams dropped by the link: undecodable (CRC, framing) or failing the signature check
    #: signed frames refused as replays (a timestamp not newer than its stream's last one, restored ones included)
    replayed: int = 0
    signing_state: str | None = None  #: the file that keeps the signing timestamps, or None
    signing_state_restored: bool = False  #: the state was read from that file at start (a restart)


def serve(
    mission,
    url: str,
    *,
    options: VehicleSimOptions = VehicleSimOptions(),
    dialect: SimDialect = PX4,
    duration: float | None = None,
    signing_key: bytes | None = None,
    signing_state: str | os.PathLike | None = None,
    disturbance: str | None = None,
    seed: int | None = None,
    stop: threading.Event | None = None,
    on_event: Callable[[float, str], None] | None = None,
    on_status: Callable[[SimulatedVehicle, float], None] | None = None,
    status_period_s: float = 0.5,
) -> ServeSummary:
    """Run the simulated vehicle in real time on ``url`` until ``duration`` (s), a signal, or ``stop``.

    ``mission`` is a loaded mission; ``signing_key`` 32 bytes (MAVLink 2
    signing: unsigned input is then dropped); ``signing_state`` the file that keeps the signing timestamps
    across restarts (:mod:`gameflight.link.signing_state`; None: not kept); ``disturbance`` a preset name;
    ``seed`` the seed of gusts and noise (default the mission's). SIGINT and
    SIGTERM end the loop cleanly when called from the main thread.
    """
    conn = MavConnection(
        url, source_system=options.system_id, source_component=options.component_id, signing_key=signing_key
    )
    keeper = None
    if signing_key is not None and signing_state is not None:
        try:
            keeper = SigningStateKeeper(conn.verifier, signing_state)
        except BaseException:
            conn.close()
            raise
    rng = np.random.default_rng(mission.sitl.seed if seed is None else seed)
    sim = build_vehicle_sim(mission, options, conn.mav, disturbance=disturbance, rng=rng, dialect=dialect)
    if conn.verifier is not None:  # a frame refused for the link's state is said, once per stream and reason
        # (frames are checked in the loop below, after ``boot`` is set)
        conn.verifier.on_refused = lambda verdict, stream: sim.events.append(
            (time.monotonic() - boot, f"signing: refused sys {stream[0]} comp {stream[1]} link {stream[2]}: "
             f"{verdict.value}")
        )  # fmt: skip
    for note in keeper.notes if keeper is not None else ():
        sim.events.append((0.0, f"signing state: {note}"))
    stop = stop or threading.Event()
    stopped_by = ["stop"]
    old_handlers = {}

    def _on_signal(signum, _frame):
        stopped_by[0] = "signal"
        stop.set()

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old_handlers[sig] = signal.signal(sig, _on_signal)
    boot = time.monotonic()
    n_events = 0
    next_status = 0.0
    max_lag = 0.0
    try:
        while not stop.is_set():
            now = time.monotonic() - boot
            if duration is not None and now >= duration:
                stopped_by[0] = "duration"
                break
            for m in sim.update(now):
                conn.send(m)
                sim.stats.sent += 1
            wake = sim.next_wakeup(now)
            if duration is not None:
                wake = min(wake, duration)
            timeout = max(0.0, wake - (time.monotonic() - boot))
            msg = conn.recv(timeout=min(timeout, 0.1))
            while msg is not None:
                for reply in sim.handle(msg, time.monotonic() - boot):
                    conn.send(reply)
                    sim.stats.sent += 1
                msg = conn.recv(0.0)
            late = (time.monotonic() - boot) - wake
            if now > 1.0 and late > max_lag:  # the first second includes imports warming up
                max_lag = late
            if on_event is not None:
                while n_events < len(sim.events):
                    on_event(*sim.events[n_events])
                    n_events += 1
            if keeper is not None:
                keeper.tick()
            if on_status is not None and now >= next_status:
                on_status(sim, now)
                next_status = now + status_period_s
    finally:
        for sig, h in old_handlers.items():
            signal.signal(sig, h)
        if keeper is not None:
            keeper.close()
        conn.close()
    st = sim.state
    return ServeSummary(
        duration_s=time.monotonic() - boot,
        received=sim.stats.received,
        sent=conn.stats.sent,
        setpoints=sim.stats.setpoints,
        setpoints_rejected=sim.stats.setpoints_rejected,
        commands=sim.stats.commands,
        final_mode=sim.mode_name,
        armed=sim.armed,
        final_position_enu=tuple(float(c) for c in st.p),
        stopped_by=stopped_by[0],
        max_loop_lag_ms=max(0.0, max_lag) * 1e3,
        bad=conn.stats.bad,
        replayed=int(conn.stats.signing.get("REPLAYED", 0)),
        signing_state=str(keeper.path) if keeper is not None else None,
        signing_state_restored=bool(keeper is not None and keeper.restored),
    )
