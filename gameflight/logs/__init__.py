"""Flight logs of every kind read into one :class:`~gameflight.logs.record.FlightRecord` (``report``, ``identify``).

:func:`read_flight` takes a ``fly`` flight folder (or its ``flight.csv``; a folder with only ``flight.tlog``, or
any ``.tlog``: the telemetry alone), a ``sitl --log`` CSV, or a PX4 ULog.
Reading is I/O above :mod:`gameflight.sim` (whose CSV reader it uses); figures are :mod:`gameflight.report`'s.
"""

from __future__ import annotations

from pathlib import Path

from gameflight.errors import InputError
from gameflight.logs.gameflight_logs import read_fly_folder, read_sitl_log, read_tlog_flight
from gameflight.logs.record import FlightRecord
from gameflight.logs.ulog import read_ulog
from gameflight.sim.log import read_log

__all__ = ["read_flight", "FlightRecord"]


def read_flight(path: str | Path) -> FlightRecord:
    """The flight at ``path``: a folder with ``flight.csv`` (fly), a ``.csv`` (sitl or fly), or a ``.ulg``."""
    path = Path(path)
    if path.is_dir():
        if (path / "flight.csv").is_file():
            return read_fly_folder(path)
        if (path / "flight.tlog").is_file():  # the telemetry log alone (a flight whose CSV was not written)
            return read_tlog_flight(path / "flight.tlog")
        raise InputError(
            f"{path}: a folder given, but it holds no flight.csv nor flight.tlog (a fly flight folder does)"
        )
    if not path.exists():
        raise InputError(f"no such log: {path}")
    suffix = path.suffix.lower()
    if suffix == ".ulg":
        return read_ulog(path)
    if suffix == ".tlog":
        return read_tlog_flight(path)
    if suffix == ".csv":
        log = read_log(path)
        if "t_mono" in log.columns:
            return read_fly_folder(path)
        return read_sitl_log(path, log)
    raise InputError(f"{path}: not a log gameflight reads (a fly folder, a .csv, a .tlog or a PX4 .ulg)")
