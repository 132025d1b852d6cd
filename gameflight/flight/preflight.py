"""Pre-flight parameter checks of a dialect: refuse before arming, or set and restore with ``--set-params``.

A dialect lists the bitmask parameters that must be set before arming
(:attr:`gameflight.link.dialect.AutopilotDialect.required_params`; ArduPilot:
GUID_OPTIONS bit 3, without which ArduCopter reads the thrust field as a climb
rate). :func:`check_required_params` reads each with PARAM_REQUEST_READ:

- all bits set: nothing to do;
- some clear, no ``--set-params``: :class:`InputError` (exit 2) naming the
  parameter, its value, the value to set and why, before anything is commanded;
- some clear, ``--set-params``: PARAM_SET to the value with the bits set, checked
  by reading it back (:class:`LinkError`, exit 3, when it does not stick), and the
  old value restored (again read back) when the returned :class:`ParamRestore`
  is left, however the flight ended.

:func:`shorten_offboard_loss` sets the autopilot's offboard-loss time (the dialect's
``offboard_loss_param``; PX4: COM_OF_LOSS_T, 1 s by default) to ``fly.offboard_loss_s`` for the
flight, before the switch: a flyer that stops (a hang, SIGSTOP, a crash) leaves the vehicle on its
last setpoint for that long, not a second. Read back (:class:`LinkError`, exit 3, when it does not
stick) and put back by the same :class:`ParamRestore`.

Every change is written to the vehicle's :class:`~gameflight.flight.param_record.ParamRecord` **before**
its PARAM_SET (and counts as changed from then on, so a set whose read-back is lost is put back too), and
leaves the record only once the original is read back: a flyer killed in flight leaves the record, and the
next ``fly`` against that vehicle (or ``gameflight restore-params``) puts the values back first.

The link is an :class:`~gameflight.flight.autopilot.AutopilotLink` (``read_param``, ``set_param``).
"""

from __future__ import annotations

from collections.abc import Callable

from gameflight.errors import InputError, LinkError
from gameflight.flight.param_record import ParamRecord, VehicleIdentity, restore_recorded

__all__ = [
    "ParamRestore",
    "check_required_params",
    "shorten_offboard_loss",
    "restore_previous_changes",
    "MAV_PARAM_TYPE_REAL32",
]

MAV_PARAM_TYPE_REAL32 = 9  #: the type of COM_OF_LOSS_T and GUID_TIMEOUT


class ParamRestore:
    """A context manager that puts back the parameters :func:`check_required_params` changed (last first).

    A restore that fails is reported through ``on_event("warning", ...)``, not raised: the flight is over; the
    parameter then stays in ``record`` (the next ``fly`` or ``gameflight restore-params`` puts it back).
    ``restored`` lists (name, old value) put back.
    """

    def __init__(
        self,
        link,
        changed: list[tuple[str, float, int]],
        timeout_s: float,
        retries: int,
        on_event,
        record: ParamRecord | None = None,
    ):
        self.link, self.changed = link, changed
        self.timeout_s, self.retries, self.on_event = timeout_s, retries, on_event
        self.record = record
        self.restored: list[tuple[str, float]] = []

    def will_set(self, name: str, old: float, new: float, param_type: int) -> None:
        """Called before a PARAM_SET: recorded on disk first, and from now on restored at the end."""
        if self.record is not None:
            try:
                self.record.add(name, old, new, param_type)  # InputError when it cannot be written: no set
            except InputError:
                self.restore()  # what was changed before goes back
                raise
        self.changed.append((name, old, param_type))

    def __enter__(self) -> ParamRestore:
        return self

    def __exit__(self, *exc) -> None:
        self.restore()

    def restore(self) -> None:
        while self.changed:
            name, old, param_type = self.changed.pop()
            try:
                self.link.set_param(name, old, param_type, self.timeout_s, self.retries)
                back = self.link.read_param(name, self.timeout_s, self.retries)
            except LinkError as exc:
                self.on_event("warning", f"{name} not restored to {old:g}: {exc}; {self._left()}")
                continue
            if abs(back - old) >= 1e-6:
                self.on_event("warning", f"{name} reads {back:g} after restoring {old:g}; {self._left()}")
                continue
            if self.record is not None:
                try:
                    self.record.remove(name)
                except OSError as exc:
                    self.on_event("warning", f"{name} restored, but {self.record.path} not updated: {exc}")
            self.restored.append((name, old))
            self.on_event("info", f"{name} restored to {old:g}")

    def _left(self) -> str:
        if self.record is None:
            return "set it back by hand"
        return (
            f"it stays in {self.record.path}: the next fly against this vehicle puts it back first, "
            "or gameflight restore-params --connection URL"
        )


def check_required_params(
    link,
    dialect,
    *,
    set_params: bool,
    timeout_s: float,
    retries: int,
    on_event: Callable[[str, str], None],
    record: ParamRecord | None = None,
) -> ParamRestore:
    """Check (or, with ``set_params``, set) the dialect's required parameters; see the module docstring.

    ``record``: where each change is written before it is made (None: nowhere, restored at the end only).
    """
    changed: list[tuple[str, float, int]] = []
    restore = ParamRestore(link, changed, timeout_s, retries, on_event, record)
    for name in dialect.reported_params:
        try:
            on_event("info", f"{name} = {link.read_param(name, timeout_s, retries):g}")
        except LinkError as exc:  # only reported: the flight does not depend on it
            on_event("warning", f"{name} not read ({exc})")
    for req in dialect.required_params:
        value = link.read_param(req.name, timeout_s, retries)
        if req.satisfied_by(value):
            on_event("info", f"{req.name} = {value:g} (bits {req.bits} set)")
            continue
        want = req.fixed(value)
        if not set_params:
            raise InputError(
                f"{dialect.name} parameter {req.name} = {value:g}: {req.why}. "
                f"Set {req.name} = {want} on the autopilot, or fly with --set-params "
                f"(sets it to {want} and restores {value:g} afterwards); nothing was commanded"
            )
        restore.will_set(req.name, value, want, req.param_type)  # a set whose answer is lost is changed too
        try:
            link.set_param(req.name, want, req.param_type, timeout_s, retries)
            back = link.read_param(req.name, timeout_s, retries)
        except LinkError:
            restore.restore()
            raise
        if not req.satisfied_by(back):
            restore.restore()
            raise LinkError(f"PARAM_SET {req.name} = {want} did not stick: it reads {back:g}; nothing was commanded")
        on_event("info", f"{req.name} set to {want} (was {value:g}; restored at the end)")
    return restore


def shorten_offboard_loss(
    link,
    dialect,
    restore: ParamRestore,
    *,
    seconds: float | None,
    timeout_s: float,
    retries: int,
    on_event: Callable[[str, str], None],
) -> None:
    """Set the dialect's offboard-loss parameter to ``seconds`` for the flight (None: leave it), read it back,
    and have ``restore`` put the old value back at the end; see the module docstring."""
    if seconds is None:
        return
    name = dialect.offboard_loss_param
    if not hasattr(link, "set_param"):
        on_event("warning", f"{name} left as it is: this backend cannot set parameters (fly.offboard_loss_s)")
        return
    try:
        old = link.read_param(name, timeout_s, retries)
    except LinkError:
        restore.restore()
        raise
    if abs(old - seconds) < 1e-6:
        on_event("info", f"{name} = {old:g} s already (fly.offboard_loss_s)")
        return
    restore.will_set(name, old, seconds, MAV_PARAM_TYPE_REAL32)  # recorded first: a lost answer is a change too
    try:
        link.set_param(name, seconds, MAV_PARAM_TYPE_REAL32, timeout_s, retries)
        back = link.read_param(name, timeout_s, retries)
    except LinkError:
        restore.restore()
        raise
    if abs(back - seconds) > 1e-6:
        restore.restore()
        raise LinkError(f"PARAM_SET {name} = {seconds:g} did not stick: it reads {back:g}; nothing was commanded")
    on_event("info", f"{name} set to {seconds:g} s for the flight (was {old:g} s; restored at the end)")


def restore_previous_changes(
    link,
    heartbeat,
    directory,
    *,
    timeout_s: float,
    retries: int,
    on_event: Callable[[str, str], None],
) -> ParamRecord:
    """The vehicle's record of changed parameters (``directory``: None for the default), with what a previous
    ``fly`` left in it put back first (:func:`~gameflight.flight.param_record.restore_recorded`; LinkError,
    exit 3, when that fails: nothing is commanded over a parameter in an unknown state)."""
    record = ParamRecord.for_vehicle(directory, VehicleIdentity.of(link.target, heartbeat))
    if record.params:
        if not hasattr(link, "set_param"):
            raise LinkError(
                f"{record.path} lists parameters a previous fly changed, and this backend cannot set parameters: "
                "restore them with gameflight restore-params; nothing was commanded"
            )
        restore_recorded(link, record, timeout_s=timeout_s, retries=retries, on_event=on_event)
    return record
