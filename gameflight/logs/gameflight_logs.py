"""gameflight's own logs as a :class:`~gameflight.logs.record.FlightRecord`: a ``sitl --log`` CSV, and a ``fly``
flight folder (``flight.csv`` + ``flight.tlog`` + ``summary.json``).

Phases:

- sitl: ``entry`` = [0, t_a) (the convergence transient before the scored window), ``tracking`` = [t_a, horizon],
  ``hold`` = (horizon, end] (the terminal hold past the schedule's horizon), t_a the window's start;
- fly: ``prestream`` = from the first setpoint the flyer sent (the offboard warm-up, from the tlog) to the first
  CSV row; ``take-off`` or ``join`` = the planned entry (summary.json), ``tracking``, and ``end`` (the calm end)
  from the CSV's ``phase`` column (1, 2); the scored window starts after the entry, as ``sitl --entry plan``'s.

The fly CSV and the tlog run on different clocks (the loop's monotonic clock, the wall clock); they are put
on one by matching each row's thrust and body rates with the SET_ATTITUDE_TARGET the flyer sent for it
(:func:`align_tlog`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from gameflight.config.files import BoundedReadError, check_bounded, max_log_bytes, read_bounded
from gameflight.errors import InputError
from gameflight.frames import euler_ned_frd, frd_to_flu, ned_to_enu, yaw_ned_to_enu
from gameflight.link.tlog import TlogMessages, mode_name, read_tlog
from gameflight.logs.record import FlightRecord, Interval, Series
from gameflight.sim.log import FlightLog, flight_log_of, read_log
from gameflight.sim.metrics import DEFAULT_WINDOW_S, resolve_window

__all__ = [
    "read_sitl_log",
    "record_of_result",
    "read_fly_folder",
    "read_tlog_flight",
    "align_tlog",
    "timeline_from_heartbeats",
]

_MAV_TYPE_GCS = 6
_MAV_AUTOPILOT_INVALID = 8
_ARMED = 128  # MAV_MODE_FLAG_SAFETY_ARMED


def _col(log: FlightLog, *names: str):
    if all(n in log.columns for n in names):
        arr = log.stack(*names) if len(names) > 1 else log[names[0]]
        if np.isfinite(arr).any():
            return arr
    return None


def read_sitl_log(path: Path, log: FlightLog | None = None) -> FlightRecord:
    """A ``gameflight sitl --log`` CSV (docs/flight-log.md); older logs without the identification columns read
    with those series absent."""
    log = log if log is not None else read_log(path)
    meta = log.meta
    t = log["t"]
    rec = FlightRecord(source="sitl", path=Path(path), meta=meta, g_m_s2=float(meta.get("g", 9.80665)))
    rec.position = Series(t, log.stack("x", "y", "z"))
    rec.position_ref = Series(t, log.stack("x_ref", "y_ref", "z_ref"))
    rec.yaw = Series(t, log["yaw"])
    rec.yaw_ref = Series(t, log["yaw_ref"])
    rec.rates_cmd = Series(t, log.stack("wx", "wy", "wz"))
    meas = _col(log, "wx_meas", "wy_meas", "wz_meas")
    if meas is not None:
        rec.rates_meas = Series(t, meas)
    else:
        rec.notes.append("no measured body rates (a log written before the wx_meas columns)")
    for attr, name in (("thrust_sent", "thrust_norm"), ("hover_estimate", "hover_throttle_est")):
        v = _col(log, name)
        if v is not None:
            setattr(rec, attr, Series(t, v))
    v = _col(log, "hover_throttle_true")
    if v is not None:
        rec.hover_true = Series(t, v)
    if rec.thrust_sent is None:
        rec.notes.append("no throttle sent: tau went to the plant directly (no sitl.vehicle_truth, estimator off)")
    a_up = _col(log, "a_up")
    if a_up is None and "vz" in log.columns and len(t) > 2:
        a_up = np.gradient(log["vz"], t)
    if a_up is not None:
        rec.a_up = Series(t, a_up)
    q = _col(log, "qw", "qx", "qy", "qz")
    if q is not None:
        cos = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
        if "a_up" in log.columns and len(cos) > 1:  # a_up is the mean over [t_k, t_k+1]: the tilt at its middle
            cos = np.concatenate([0.5 * (cos[:-1] + cos[1:]), cos[-1:]])
        rec.tilt_cos = Series(t, cos)
    sat_names = tuple(c for c in log.columns if c.startswith("sat_"))
    if sat_names:
        rec.saturation = Series(t, log.stack(*sat_names))
        rec.saturation_names = tuple(n.removeprefix("sat_") for n in sat_names)
    if len(t) > 1:
        rec.loop_period = Series(t[1:], np.diff(t))
    t_end = float(t[-1]) if len(t) else 0.0
    w = meta.get("window_s")
    a, b = resolve_window(tuple(w) if w is not None else None, t_end)
    rec.window_s = (a, min(b, t_end))
    horizon = float(meta.get("horizon_s", t_end))
    rec.phases = [Interval(0.0, a, "entry"), Interval(a, min(horizon, t_end), "tracking")]
    if horizon < t_end:
        rec.phases.append(Interval(horizon, t_end, "hold"))
    rec.armed = [Interval(0.0, t_end, "armed")]
    rec.modes = [Interval(0.0, t_end, "in-process sitl")]
    return rec


def record_of_result(result, name: str = "sitl flight") -> FlightRecord:
    """The record of an in-process :class:`~gameflight.sim.flight.FlightResult`, as its log would read back."""
    return read_sitl_log(Path(name), flight_log_of(result))


def align_tlog(log: FlightLog, sent: TlogMessages):
    """The map wall-clock time (s since the epoch) -> flight time, or None when fewer than a tenth of the rows match.

    Each CSV row is matched to the SET_ATTITUDE_TARGET frame sent for it (the same float32 thrust, in order).
    Between matched pairs the map interpolates them; outside it keeps the end pair's offset (slope 1). On a real
    flight both clocks run at the same rate and this is one offset; the lockstep harness's simulated clock does
    not, and the pairs follow it.
    """
    thr = sent.array("thrust").astype(np.float32)
    tu = np.asarray(sent.t_unix_s)
    rows_thr = log["thrust_norm"].astype(np.float32)
    t_rows = log["t"]
    j = 0
    pairs_unix, pairs_flight = [], []
    for k in range(len(log)):
        for jj in range(j, min(j + 400, len(thr))):
            if thr[jj] == rows_thr[k]:
                pairs_unix.append(tu[jj])
                pairs_flight.append(t_rows[k])
                j = jj + 1
                break
    if len(pairs_unix) < max(3, len(log) // 10):
        return None
    pu, pf = np.asarray(pairs_unix), np.asarray(pairs_flight)
    keep = np.concatenate([[True], np.diff(pu) > 0])  # strictly increasing for interp
    pu, pf = pu[keep], pf[keep]

    def to_flight(t_unix):
        t_unix = np.asarray(t_unix, float)
        inside = np.interp(t_unix, pu, pf)
        return np.where(
            t_unix < pu[0], t_unix - pu[0] + pf[0], np.where(t_unix > pu[-1], t_unix - pu[-1] + pf[-1], inside)
        )

    return to_flight


def timeline_from_heartbeats(hb: TlogMessages, to_flight) -> tuple[list, list, int | None]:
    """(modes, armed) Intervals from the vehicle's HEARTBEATs (times mapped by ``to_flight``) and its sysid."""
    types = hb.array("type")
    autopilots = hb.array("autopilot")
    vehicle = (types != _MAV_TYPE_GCS) & (autopilots != _MAV_AUTOPILOT_INVALID)
    if not vehicle.any():
        return [], [], None
    hb = hb.select(vehicle)
    t = to_flight(np.asarray(hb.t_unix_s))
    sysid = hb.src[0][0]
    custom = hb.array("custom_mode").astype(np.int64)
    base = hb.array("base_mode").astype(np.int64)
    ap = int(hb.array("autopilot")[0])
    modes, armed = [], []
    start = 0
    for i in range(1, len(t) + 1):
        if i == len(t) or custom[i] != custom[start]:
            modes.append(Interval(float(t[start]), float(t[min(i, len(t) - 1)]), mode_name(ap, int(custom[start]))))
            start = i
    is_armed = (base & _ARMED) != 0
    start = None
    for i, a in enumerate(is_armed):
        if a and start is None:
            start = i
        if start is not None and (not a or i == len(t) - 1):
            armed.append(Interval(float(t[start]), float(t[i]), "armed"))
            start = None
    return modes, armed, sysid


def check_log(path: Path, kind: str, what: str) -> None:
    """InputError unless ``path`` is a regular file within the bound of its ``kind`` (checked before pyulog or
    pymavlink opens it: a FIFO would hang them, a sparse 3 GB file would keep them parsing zeros)."""
    try:
        check_bounded(path, max_log_bytes(kind), what)
    except BoundedReadError as exc:
        raise InputError(f"{path}: {exc.message}") from None


def read_summary(folder: Path) -> tuple[dict, str | None]:
    """The ``summary.json`` in ``folder`` ({} when there is none) and a note when it was there but not read.

    Bounded (:func:`~gameflight.config.files.max_log_bytes` ``summary``), a regular file, a JSON object: a list
    or a number there (a hand-edited or hostile file) is left out with the note, the rest of the flight is read.
    """
    path = Path(folder) / "summary.json"
    if not path.exists():
        return {}, None
    try:
        summary = json.loads(read_bounded(path, max_log_bytes("summary"), "summary.json").decode("utf-8"))
    except BoundedReadError as exc:
        return {}, f"{path} unreadable ({exc.message}): left out"
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        return {}, f"{path} unreadable (not JSON: {exc}): left out"
    if not isinstance(summary, dict):
        return {}, f"{path} is JSON {type(summary).__name__}, not an object (a mapping): left out"
    return summary, None


def read_fly_folder(folder: Path) -> FlightRecord:
    """A ``fly`` flight folder: ``flight.csv`` (required), ``flight.tlog`` and ``summary.json`` (if there)."""
    folder = Path(folder)
    csv_path = folder / "flight.csv" if folder.is_dir() else folder
    folder = csv_path.parent
    log = read_log(csv_path)
    if "t_mono" not in log.columns:
        raise InputError(f"{csv_path}: not a fly log (no t_mono column); a sitl log is read as a file")
    t = log["t"]
    rec = FlightRecord(source="fly", path=folder, meta=log.meta)
    rec.position = Series(t, log.stack("x", "y", "z"))
    rec.position_ref = Series(t, log.stack("x_ref", "y_ref", "z_ref"))
    rec.yaw = Series(t, log["yaw"])
    rec.yaw_ref = Series(t, log["yaw_ref"])
    rec.rates_cmd = Series(t, log.stack("wx", "wy", "wz"))
    rec.thrust_sent = Series(t, log["thrust_norm"])
    rec.hover_estimate = Series(t, log["hover_throttle_est"])
    if len(t) > 2:
        rec.a_up = Series(t, np.gradient(log["vz"], t))
        rec.loop_period = Series(t[1:], np.diff(log["t_mono"]))
    rec.pose_age = Series(t, log["pose_age_s"])
    rec.saturation = Series(t, log["saturated"][:, None])
    rec.saturation_names = ("any",)
    summary, note = read_summary(folder)
    if note:
        rec.notes.append(note)
    rec.meta = dict(log.meta) | {"summary": summary}
    _fly_phases(rec, log["phase"], t, summary)
    tlog_path = folder / "flight.tlog"
    if not tlog_path.is_file():
        rec.notes.append("no flight.tlog: no measured rates, mode or armed timeline")
        _end_reason(rec, summary, float(t[-1]) if len(t) else 0.0)
        return rec
    check_log(tlog_path, "tlog", "telemetry log")
    msgs = read_tlog(
        tlog_path,
        (
            "HEARTBEAT",
            "ATTITUDE",
            "ATTITUDE_QUATERNION",
            "SET_ATTITUDE_TARGET",
            "STATUSTEXT",
            "COMMAND_LONG",
            "COMMAND_ACK",
        ),
    )
    sent = msgs.get("SET_ATTITUDE_TARGET")
    to_flight = align_tlog(log, sent) if sent is not None and len(log) else None
    if to_flight is None:
        rec.notes.append("the tlog could not be aligned with the CSV (no setpoint matched): tlog series left out")
        _end_reason(rec, summary, float(t[-1]) if len(t) else 0.0)
        return rec

    hb = msgs.get("HEARTBEAT")
    sysid = None
    if hb is not None:
        rec.modes, rec.armed, sysid = timeline_from_heartbeats(hb, to_flight)
    _attitude_series(rec, msgs, sysid, to_flight)
    if sent is not None:
        t_first = float(to_flight(sent.t_unix_s[0]))
        track_start = rec.phases[0].t0_s if rec.phases else float(t[0])
        if t_first < track_start:
            rec.phases.insert(0, Interval(t_first, track_start, "prestream"))
    _handover(rec, msgs, to_flight, summary, float(t[-1]) if len(t) else 0.0)
    st = msgs.get("STATUSTEXT")
    if st is not None:
        sev = st.array("severity")
        for i in np.flatnonzero(sev <= 4):  # EMERGENCY .. WARNING
            tt = float(to_flight(st.t_unix_s[i]))
            rec.failsafes.append(Interval(tt, tt, str(st.fields["text"][i]).strip()))
    _end_reason(rec, summary, float(t[-1]) if len(t) else 0.0)
    return rec


#: the planned entry's kind (summary.json ``entry.kind``) -> its phase's name
ENTRY_PHASE = {"takeoff": "take-off", "join": "join"}


def _fly_phases(rec: FlightRecord, phase: np.ndarray, t: np.ndarray, summary: dict) -> None:
    """The phases of a fly CSV: the planned entry (``summary.json``: its kind and ``entry_s``; the CSV's tracking
    rows start at schedule time 0, the entry's first), ``tracking``, ``end`` (the calm end, phase 2), and the
    scored window shifted by the entry as ``sitl --entry plan`` shifts it (the default window after the entry)."""
    runs = []
    for code, name in ((1, "tracking"), (2, "end")):
        m = phase == code
        if m.any():
            runs.append(Interval(float(t[m][0]), float(t[m][-1]), name))
    for i in range(len(runs) - 1):  # a phase ends where the next begins
        runs[i] = Interval(runs[i].t0_s, runs[i + 1].t0_s, runs[i].label)
    entry = summary.get("entry")
    entry = entry if isinstance(entry, dict) else {}
    entry_s = entry.get("entry_s") if entry.get("mode") == "plan" else None
    shift = 0.0
    if runs and runs[0].label == "tracking" and isinstance(entry_s, (int, float)) and entry_s > 0:
        track = runs[0]
        t_switch = min(max(float(entry_s), track.t0_s), track.t1_s)
        label = ENTRY_PHASE.get(str(entry.get("kind")), "entry")
        runs[0:1] = [Interval(track.t0_s, t_switch, label), Interval(t_switch, track.t1_s, "tracking")]
        shift = float(entry_s)
    rec.phases = runs
    track = [p for p in rec.phases if p.label == "tracking"]
    t_end_track = track[0].t1_s if track else (float(t[-1]) if len(t) else 0.0)
    w0, w1 = DEFAULT_WINDOW_S
    rec.window_s = resolve_window((w0 + shift, (w1 + shift) if w1 is not None else None), t_end_track)


_CMD_DO_SET_MODE = 176


def _handover(rec: FlightRecord, msgs: dict, to_flight, summary: dict, t_end: float) -> None:
    """The handover at the end (summary.json ``handover_mode``): the vehicle's heartbeat in the new mode often
    comes after the tlog closed; the flyer's last DO_SET_MODE and its COMMAND_ACK are in it. The mode timeline
    then ends in the handover's mode from the command on (``(not acknowledged)`` without an accepting ack)."""
    mode = summary.get("handover_mode")
    mode = str(mode) if mode else None
    cmds = msgs.get("COMMAND_LONG")
    if not mode or cmds is None or not rec.modes or rec.modes[-1].label == mode:
        return
    idx = [i for i, c in enumerate(cmds.fields.get("command", [])) if int(c) == _CMD_DO_SET_MODE]
    if not idx:
        return
    t_cmd_unix = cmds.t_unix_s[idx[-1]]
    t_cmd = float(to_flight(t_cmd_unix))
    if t_cmd < rec.modes[-1].t0_s:
        return
    acks = msgs.get("COMMAND_ACK")
    acked = False
    if acks is not None:
        for tu, c, r in zip(acks.t_unix_s, acks.fields.get("command", []), acks.fields.get("result", [])):
            if tu >= t_cmd_unix and int(c) == _CMD_DO_SET_MODE:
                acked = int(r) == 0
                break
    last = rec.modes[-1]
    rec.modes[-1] = Interval(last.t0_s, t_cmd, last.label)
    label = mode if acked or summary.get("handover_acked") else f"{mode} (not acknowledged)"
    rec.modes.append(Interval(t_cmd, max(t_cmd + 0.5, t_end, last.t1_s), label))  # held from then on: drawn 0.5 s


def _attitude_series(rec: FlightRecord, msgs: dict, sysid, to_flight) -> None:
    """Measured body rates (FLU) and tilt from the vehicle's ATTITUDE or ATTITUDE_QUATERNION (what fly asks a PX4
    for, at its telemetry rate: rollspeed, pitchspeed, yawspeed body FRD, q1..q4 = w, x, y, z NED -> FRD),
    whichever the tlog holds more of (the rate loop's fit needs the denser one)."""
    found = {}
    for kind in ("ATTITUDE", "ATTITUDE_QUATERNION"):
        att = msgs.get(kind)
        if att is not None and sysid is not None:
            att = att.select(np.array([s[0] == sysid for s in att.src], bool))
        if att is not None and len(att.t_unix_s) > 1:
            found[kind] = att
    if found:
        kind = max(found, key=lambda k: len(found[k].t_unix_s))
        att = found[kind]
        ta = to_flight(att.t_unix_s)
        frd = np.column_stack([att.array("rollspeed"), att.array("pitchspeed"), att.array("yawspeed")])
        rec.rates_meas = Series(ta, frd_to_flu(frd))
        if kind == "ATTITUDE":
            roll, pitch = att.array("roll"), att.array("pitch")
        else:
            q_ned_frd = np.column_stack([att.array(f"q{i}") for i in range(1, 5)])
            rpy = euler_ned_frd(q_ned_frd)
            roll, pitch = rpy[:, 0], rpy[:, 1]
        rec.tilt_cos = Series(ta, np.cos(roll) * np.cos(pitch))
        rec.notes.append(f"measured rates and attitude from the tlog's {kind} ({len(att.t_unix_s)} messages)")


def read_tlog_flight(tlog_path: Path) -> FlightRecord:
    """A flight from its telemetry log alone (a fly folder whose CSV is missing, or any ``.tlog``): the vehicle's
    position (LOCAL_POSITION_NED), attitude and rates (ATTITUDE / ATTITUDE_QUATERNION), the setpoints sent
    (SET_ATTITUDE_TARGET: body rates, thrust), modes and arming. Time 0 is the first setpoint sent (else the first
    message). No reference: no tracking error, no phases beyond those the summary.json beside it gives none of."""
    tlog_path = Path(tlog_path)
    check_log(tlog_path, "tlog", "telemetry log")
    msgs = read_tlog(
        tlog_path,
        ("HEARTBEAT", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "SET_ATTITUDE_TARGET", "STATUSTEXT",
         "COMMAND_LONG", "COMMAND_ACK"),
    )  # fmt: skip
    if not msgs:
        raise InputError(f"{tlog_path}: no MAVLink messages in it (not a telemetry log)")
    sent = msgs.get("SET_ATTITUDE_TARGET")
    firsts = [m.t_unix_s[0] for m in msgs.values() if m.t_unix_s]
    t0_unix = sent.t_unix_s[0] if sent is not None and sent.t_unix_s else min(firsts)

    def to_flight(t_unix):
        return np.asarray(t_unix, float) - t0_unix

    folder = tlog_path.parent
    summary, note = read_summary(folder)
    rec = FlightRecord(source="tlog", path=tlog_path, meta={"summary": summary})
    if note:
        rec.notes.append(note)
    rec.notes.append("telemetry log only (no flight.csv): no reference, no tracking error")
    sysid = None
    hb = msgs.get("HEARTBEAT")
    if hb is not None:
        rec.modes, rec.armed, sysid = timeline_from_heartbeats(hb, to_flight)

    def own(kind):
        m = msgs.get(kind)
        if m is not None and sysid is not None:
            m = m.select(np.array([s[0] == sysid for s in m.src], bool))
        return m if m is not None and len(m.t_unix_s) else None

    pos = own("LOCAL_POSITION_NED")
    if pos is not None:
        tp = to_flight(pos.t_unix_s)
        rec.position = Series(tp, ned_to_enu(np.column_stack([pos.array(c) for c in ("x", "y", "z")])))
        v_enu = ned_to_enu(np.column_stack([pos.array(c) for c in ("vx", "vy", "vz")]))
        if len(tp) > 2:
            rec.a_up = Series(tp, np.gradient(v_enu[:, 2], tp))
    _attitude_series(rec, msgs, sysid, to_flight)
    q = own("ATTITUDE_QUATERNION")
    att = own("ATTITUDE")
    if q is not None:
        rpy = euler_ned_frd(np.column_stack([q.array(f"q{i}") for i in range(1, 5)]))
        rec.yaw = Series(to_flight(q.t_unix_s), np.asarray(yaw_ned_to_enu(rpy[:, 2])))
    elif att is not None:
        rec.yaw = Series(to_flight(att.t_unix_s), np.asarray(yaw_ned_to_enu(att.array("yaw"))))
    if sent is not None and sent.t_unix_s:
        ts = to_flight(sent.t_unix_s)
        frd = np.column_stack([sent.array(c) for c in ("body_roll_rate", "body_pitch_rate", "body_yaw_rate")])
        rec.rates_cmd = Series(ts, frd_to_flu(frd))
        rec.thrust_sent = Series(ts, sent.array("thrust"))
        if len(ts) > 1:
            rec.loop_period = Series(ts[1:], np.diff(ts))
    st = msgs.get("STATUSTEXT")
    if st is not None:
        for i in np.flatnonzero(st.array("severity") <= 4):
            tt = float(to_flight(st.t_unix_s[i]))
            rec.failsafes.append(Interval(tt, tt, str(st.fields["text"][i]).strip()))
    t_end = rec.t_span_s[1]
    _handover(rec, msgs, to_flight, summary, t_end)
    _end_reason(rec, summary, t_end)
    return rec


def _end_reason(rec: FlightRecord, summary: dict, t_end: float) -> None:
    reason = summary.get("reason")
    reason = str(reason) if reason else None
    if reason and reason != "completed" and math.isfinite(t_end):
        rec.failsafes.append(Interval(t_end, t_end, f"end: {reason}"))
