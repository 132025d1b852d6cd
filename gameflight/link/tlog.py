"""Reading a telemetry log (``flight.tlog``, written by :class:`~gameflight.link.connection.MavConnection`).

A tlog is a sequence of ``[uint64 big-endian microseconds since the Unix epoch][MAVLink frame]``, every frame
sent and received (pymavlink's format; QGroundControl's). :func:`read_tlog` decodes it with pymavlink's own
reader and returns, per message type, the wall-clock times and the fields as plain numbers, with the sender's
system and component ids (so the vehicle's HEARTBEAT is told from the flyer's). Modes are named by the
autopilot dialect of the vehicle's heartbeat (PX4 or ArduPilot).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gameflight.errors import InputError
from gameflight.link.dialects import DIALECTS

__all__ = ["TlogMessages", "read_tlog", "mode_name"]


@dataclass
class TlogMessages:
    """Messages of one type: ``t_unix_s`` (n,), ``src`` [(system, component)], ``fields`` name -> list of values."""

    t_unix_s: list = field(default_factory=list)
    src: list = field(default_factory=list)
    fields: dict = field(default_factory=dict)

    def array(self, name: str) -> np.ndarray:
        return np.asarray(self.fields.get(name, []), dtype=float)

    def select(self, keep: np.ndarray) -> TlogMessages:
        """The messages where ``keep`` (bool, (n,)) is true."""
        idx = np.flatnonzero(keep)
        return TlogMessages(
            [self.t_unix_s[i] for i in idx],
            [self.src[i] for i in idx],
            {k: [v[i] for i in idx] for k, v in self.fields.items()},
        )


def read_tlog(path: str | os.PathLike, types: tuple[str, ...] | None = None) -> dict[str, TlogMessages]:
    """Every message of a tlog by type (only ``types`` when given); InputError if it cannot be read."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"no such telemetry log: {path}")
    from pymavlink import mavutil  # lazily: a command that reads no tlog (sitl, plan) does not load pymavlink

    # mavlogfile, not mavlink_connection: that one chooses by the name (a path with "/bin/" in it is *executed*,
    # one with a ":" becomes a UDP socket, ".bin" a dataflash log) and its mmap reader raised AttributeError on
    # bytes appended to a tlog (issue 22 item 9); mavlogfile's robust parser skips them as BAD_DATA
    mavutil.set_dialect("common")
    try:
        mlog = mavutil.mavlogfile(str(path), robust_parsing=True)
    except OSError as exc:
        raise InputError(f"cannot read the telemetry log {path}: {exc}") from None
    out: dict[str, TlogMessages] = {}
    try:
        while True:
            try:
                msg = mlog.recv_match(type=list(types) if types else None)
            except Exception as exc:  # pymavlink raises bare exceptions on a corrupt file: keep what was read
                if not out:
                    raise InputError(f"{path}: not a readable telemetry log ({type(exc).__name__}: {exc})") from None
                break
            if msg is None:
                break
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            rec = out.setdefault(kind, TlogMessages())
            rec.t_unix_s.append(float(getattr(msg, "_timestamp", np.nan)))
            rec.src.append((msg.get_srcSystem(), msg.get_srcComponent()))
            for name in msg.get_fieldnames():
                v = getattr(msg, name)
                if isinstance(v, (list, tuple)):
                    for i, vi in enumerate(v):
                        rec.fields.setdefault(f"{name}[{i}]", []).append(vi)
                else:
                    rec.fields.setdefault(name, []).append(v)
    finally:
        mlog.close()
    return out


def mode_name(autopilot_type: int, custom_mode: int) -> str:
    """The mode's name in the autopilot's dialect (``custom_mode N`` for an autopilot gameflight does not speak)."""
    dialect = DIALECTS.get(int(autopilot_type))
    if dialect is None:
        return f"custom_mode {int(custom_mode)}"
    try:
        return dialect.decode_mode(int(custom_mode)).name
    except (ValueError, KeyError):
        return f"custom_mode {int(custom_mode)}"
