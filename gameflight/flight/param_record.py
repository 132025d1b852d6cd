"""The parameters fly changed on a vehicle, kept on disk until they are back: a killed flyer restores next time.

``fly`` changes autopilot parameters for a flight (the offboard-loss time, ``fly.offboard_loss_s``: PX4
COM_OF_LOSS_T, ArduPilot GUID_TIMEOUT; with ``--set-params`` the dialect's required bits, ArduPilot
GUID_OPTIONS) and puts them back at the end. A flyer that dies (SIGKILL, a crash, a power cut) cannot put
anything back: before this record, PX4 kept COM_OF_LOSS_T = 0.5 for good, and the next ``fly`` took 0.5 for
the vehicle's own value ("already 0.5") and "restored" 0.5 after its flight (issue 22, items 1 and 2).

So each change is written down **before** the PARAM_SET goes out (atomically: a temporary file, fsync,
``os.replace``, the folder fsynced; mode 0600) with the vehicle's identity, the parameter, its original and
its new value, and removed only once the original is put back and read back. A set whose read-back is lost
counts as changed (the vehicle may well have applied it). On the next ``fly`` against the same vehicle the
record is restored first (:func:`restore_recorded`), before anything else is read or set, and
``gameflight restore-params --connection URL`` does the same by hand.

A recorded parameter is put back only when the vehicle still reads fly's value: one that reads the original
already (a set that never reached the vehicle) is dropped from the record, one that reads a third value
(changed since by someone else) is left as it is and dropped, with a warning.

Identity: the autopilot heartbeat's system and component ids and its MAV_AUTOPILOT type (what a MAVLink
peer can tell of a vehicle without more requests). File, one per vehicle, at most 64 kB::

    $XDG_STATE_HOME/gameflight/params-system1-component1-autopilot12.json   (~/.local/state by default)
    {"format": "gameflight-param-record", "version": 1,
     "vehicle": {"system": 1, "component": 1, "autopilot": 12},
     "params": [{"name": "COM_OF_LOSS_T", "original": 1.0, "new": 0.5, "param_type": 9}, ...]}
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from gameflight.errors import InputError, LinkError
from gameflight.link.state_file import read_state_document, write_state_document

__all__ = [
    "ParamRecord",
    "RecordedParam",
    "VehicleIdentity",
    "default_record_dir",
    "restore_recorded",
    "MAX_RECORD_BYTES",
]

FORMAT = "gameflight-param-record"
VERSION = 1
MAX_RECORD_BYTES = 64 * 1024
#: two values of one parameter that differ by less than this are the same (REAL32 on the wire)
SAME = 1e-6


@dataclass(frozen=True)
class VehicleIdentity:
    """Who a record is about: the autopilot heartbeat's ids and its MAV_AUTOPILOT type."""

    system: int
    component: int
    autopilot: int

    @classmethod
    def of(cls, target: tuple[int, int], heartbeat) -> VehicleIdentity:
        return cls(int(target[0]), int(target[1]), int(heartbeat.autopilot))

    @property
    def file_name(self) -> str:
        return f"params-system{self.system}-component{self.component}-autopilot{self.autopilot}.json"

    def __str__(self) -> str:
        return f"system {self.system} component {self.component} (autopilot type {self.autopilot})"


@dataclass
class RecordedParam:
    """One parameter fly changed: its name, the vehicle's value before, fly's value, its MAV_PARAM_TYPE."""

    name: str
    original: float
    new: float
    param_type: int


def default_record_dir() -> Path:
    """``$XDG_STATE_HOME/gameflight`` (``~/.local/state/gameflight``): where the records live by default."""
    base = os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local", "state")
    return Path(base) / "gameflight"


def _same(a: float, b: float) -> bool:
    return abs(float(a) - float(b)) < SAME


@dataclass
class ParamRecord:
    """The record of one vehicle (see the module docstring): :meth:`add` before a set, :meth:`remove` after a
    confirmed restore; the file exists exactly while :attr:`params` is not empty."""

    path: Path
    vehicle: VehicleIdentity
    params: list[RecordedParam] = field(default_factory=list)

    @classmethod
    def for_vehicle(cls, directory: str | os.PathLike | None, vehicle: VehicleIdentity) -> ParamRecord:
        """The record of ``vehicle`` in ``directory`` (None: :func:`default_record_dir`): loaded if it exists."""
        path = Path(directory if directory is not None else default_record_dir()) / vehicle.file_name
        record = cls(path, vehicle)
        record.params = _load(path, vehicle)
        return record

    def get(self, name: str) -> RecordedParam | None:
        return next((p for p in self.params if p.name == name), None)

    def add(self, name: str, original: float, new: float, param_type: int) -> None:
        """Write down (durably) that ``name`` goes from ``original`` to ``new``; call before the PARAM_SET.

        A parameter already recorded keeps its first original (the vehicle's own value). :class:`InputError`
        when the record cannot be written: then nothing may be set.
        """
        entry = self.get(name)
        if entry is None:
            self.params.append(RecordedParam(name, float(original), float(new), int(param_type)))
        else:
            entry.new = float(new)
        try:
            self._save()
        except OSError as exc:
            if entry is None:
                self.params.pop()
            raise InputError(
                f"cannot write the record of changed parameters {self.path}: {exc.strerror or exc}; "
                f"{name} was not set (nothing was commanded)"
            ) from None

    def remove(self, name: str) -> None:
        """``name`` is back at its original (read back): out of the record; the file goes with the last one."""
        self.params = [p for p in self.params if p.name != name]
        self._save()

    def _save(self) -> None:
        if not self.params:
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass
            _fsync_dir(self.path.parent)
            return
        doc = {
            "format": FORMAT,
            "version": VERSION,
            "vehicle": {
                "system": self.vehicle.system,
                "component": self.vehicle.component,
                "autopilot": self.vehicle.autopilot,
            },
            "params": [vars(p) for p in self.params],
        }
        write_state_document(self.path, doc, indent=1, folder_mode=0o700)
        _fsync_dir(self.path.parent)


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _bad(path: Path, why: str) -> InputError:
    return InputError(
        f"record of changed parameters {path}: {why}; check the vehicle's parameters by hand, then remove the file"
    )


def _load(path: Path, vehicle: VehicleIdentity) -> list[RecordedParam]:
    """The recorded parameters at ``path`` ([] when there is no file); :class:`InputError` for a bad file."""
    doc = read_state_document(path, max_bytes=MAX_RECORD_BYTES, fmt=FORMAT, version=VERSION, bad=_bad)
    if doc is None:
        return []
    want = {"system": vehicle.system, "component": vehicle.component, "autopilot": vehicle.autopilot}
    if doc.get("vehicle") != want:
        raise _bad(path, f"is about {doc.get('vehicle')!r:.80}, not {vehicle}")
    rows = doc.get("params")
    if not isinstance(rows, list):
        raise _bad(path, "has no list of params")
    out = []
    for row in rows:
        ok = (
            isinstance(row, dict)
            and set(row) == {"name", "original", "new", "param_type"}
            and isinstance(row["name"], str)
            and 0 < len(row["name"]) <= 16
            and row["name"].isascii()
            and row["name"].isprintable()
            and all(isinstance(row[k], (int, float)) and not isinstance(row[k], bool) for k in ("original", "new"))
            and all(math.isfinite(row[k]) for k in ("original", "new"))
            and isinstance(row["param_type"], int)
            and 1 <= row["param_type"] <= 10
        )
        if not ok:
            raise _bad(path, f"has a bad entry {row!r:.80}")
        out.append(RecordedParam(row["name"], float(row["original"]), float(row["new"]), row["param_type"]))
    return out


def restore_recorded(
    link, record: ParamRecord, *, timeout_s: float, retries: int, on_event: Callable[[str, str], None]
) -> list[tuple[str, float]]:
    """Put back what ``record`` holds (see the module docstring), last change first; the (name, value) restored.

    Each parameter is read first: still fly's value -> PARAM_SET to the original, read
    back, out of the record; already the original -> out of the record; a parameter that cannot be read or
    set stays in the record and :class:`LinkError` is raised (nothing else may be changed over it).
    """
    restored: list[tuple[str, float]] = []
    if not record.params:
        return restored
    names = ", ".join(f"{p.name} (set to {p.new:g}, was {p.original:g})" for p in record.params)
    on_event("warning", f"a previous fly left parameters changed on {record.vehicle} (record {record.path}): {names}")
    for p in list(reversed(record.params)):
        try:
            now = link.read_param(p.name, timeout_s, retries)
        except LinkError as exc:
            raise LinkError(
                f"{p.name}, changed by a previous fly, cannot be read to restore it ({exc}); it stays in "
                f"{record.path}; nothing was commanded"
            ) from None
        if _same(now, p.original):
            record.remove(p.name)
            on_event("info", f"{p.name} = {now:g}: already back at its original value")
            continue
        if not _same(now, p.new):
            record.remove(p.name)
            on_event(
                "warning",
                f"{p.name} = {now:g}, neither fly's {p.new:g} nor the original {p.original:g}: changed since by "
                f"someone else, left as it is (dropped from the record)",
            )
            continue
        try:
            link.set_param(p.name, p.original, p.param_type, timeout_s, retries)
            back = link.read_param(p.name, timeout_s, retries)
        except LinkError as exc:
            raise LinkError(
                f"{p.name} not restored to {p.original:g} ({exc}); it stays in {record.path}; nothing was commanded"
            ) from None
        if not _same(back, p.original):
            raise LinkError(
                f"{p.name} reads {back:g} after restoring {p.original:g}; it stays in {record.path}; "
                "nothing was commanded"
            )
        record.remove(p.name)
        restored.append((p.name, p.original))
        on_event("info", f"{p.name} restored to {p.original:g} (left at {p.new:g} by a previous fly)")
    return restored
