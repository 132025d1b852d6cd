"""Run the lossy relay (``gameflight relay``): options checked, sockets opened, run until the end; no printing.

:func:`run_relay` returns the relay's :class:`~gameflight.link.relay.RelayStats`;
``on_start(RelayStart)`` is told, once the listen socket is bound, what runs.
"""

from __future__ import annotations

import math
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydantic import ValidationError

from gameflight.config.relay import RelayOptions, parse_blackout
from gameflight.errors import InputError, LinkError
from gameflight.link.connection import parse_url
from gameflight.link.relay import LossyRelay, RelayStats

__all__ = ["RelayStart", "relay_options", "run_relay"]


@dataclass(frozen=True)
class RelayStart:
    """What is about to run (told to ``on_start`` once the listen socket is bound)."""

    listen_host: str
    listen_port: int
    forward: str  #: the forward URL as given
    options: RelayOptions
    seed: int


def udp_address(url: str, want: str, option: str) -> tuple[str, int]:
    """(host, port) of a ``udpin:`` or ``udpout:`` URL (``want``); ``option`` names it in the error."""
    try:
        ep = parse_url(url)
    except LinkError as exc:
        raise InputError(f"{option}: {exc}") from None
    if ep.scheme != want:
        raise InputError(f"{option} {url!r}: the relay takes {want}:HOST:PORT here")
    return ep.host, ep.port


def relay_options(
    *,
    loss: float = 0.0,
    duplicate: float = 0.0,
    reorder: float = 0.0,
    delay_ms: float = 0.0,
    jitter_ms: float = 0.0,
    blackout: list[str] | None = None,
    origin: str = "first",
) -> RelayOptions:
    """:class:`RelayOptions` from the command's values; an invalid one raises :class:`InputError` naming its option."""
    try:
        return RelayOptions(
            loss=loss,
            duplicate=duplicate,
            reorder=reorder,
            delay_ms=delay_ms,
            jitter_ms=jitter_ms,
            blackouts=tuple(parse_blackout(b) for b in (blackout or [])),
            origin=origin,
        )
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        raise InputError(
            f"relay option --{'-'.join(str(x) for x in err['loc']).replace('_', '-')}: {err['msg']}"
        ) from None


def run_relay(
    *,
    listen: str,
    forward: str,
    loss: float = 0.0,
    duplicate: float = 0.0,
    reorder: float = 0.0,
    delay_ms: float = 0.0,
    jitter_ms: float = 0.0,
    blackout: list[str] | None = None,
    origin: str = "first",
    seed: int = 0,
    duration: float | None = None,
    on_start: Callable[[RelayStart], None] | None = None,
) -> RelayStats:
    """Relay between ``listen`` (udpin:HOST:PORT) and ``forward`` (udpout:HOST:PORT) until ``duration`` (s),
    SIGINT or SIGTERM.

    The faults are drawn from ``numpy.random.default_rng(seed)``. SIGINT and
    SIGTERM end it cleanly when called from the main thread.
    """
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise InputError(f"--duration must be a positive number of seconds, not {duration!r}")
    options = relay_options(
        loss=loss,
        duplicate=duplicate,
        reorder=reorder,
        delay_ms=delay_ms,
        jitter_ms=jitter_ms,
        blackout=blackout,
        origin=origin,
    )
    relay = LossyRelay(
        udp_address(listen, "udpin", "--listen"),
        udp_address(forward, "udpout", "--forward"),
        options,
        np.random.default_rng(seed),
    )
    stop = threading.Event()
    old = {}

    def _on_signal(_signum, _frame):
        stop.set()

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, _on_signal)
    try:
        if on_start is not None:
            host, port = relay.listen_address
            on_start(RelayStart(listen_host=host, listen_port=port, forward=forward, options=options, seed=seed))
        relay.run(stop, duration)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        relay.close()
    return relay.stats
