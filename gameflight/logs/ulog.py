"""A PX4 ULog (``.ulg``, read with pyulog) as a :class:`~gameflight.logs.record.FlightRecord`.

Topics (fields looked up by name; a missing topic leaves its series out and says so in ``notes``):

| record series | topic.field | conversion |
|---|---|---|
| position, a_up | vehicle_local_position x, y, z; az | NED -> ENU; ``a_up = -az`` |
| yaw, tilt_cos | vehicle_attitude q (FRD -> NED) | -> the paper's FLU -> ENU, yaw; ``R[2, 2]`` |
| position_ref, yaw_ref | vehicle_local_position_setpoint (else trajectory_setpoint) x, y, z, yaw | NED -> ENU |
| rates_cmd | vehicle_rates_setpoint roll, pitch, yaw | FRD -> FLU |
| rates_meas | vehicle_angular_velocity xyz on timestamp_sample | FRD -> FLU |
| thrust_sent | vehicle_thrust_setpoint -xyz[2] (else vehicle_rates_setpoint -thrust_body[2], | normalised |
|  | else actuator_controls_0 control[3]) | |
| hover_estimate | hover_thrust_estimate hover_thrust where valid | normalised |
| motor_signal | actuator_outputs output[0..n-1] mean, scaled by PWM_MAIN_MIN/MAX (else 1000..2000 us, or 0..1) | 0..1 |
| saturation | rate_ctrl_status / control_allocator_status unallocated thrust, when logged | flags |
| modes, armed, failsafes | vehicle_status nav_state, arming_state (2 = armed), failsafe | intervals |
| in_air | vehicle_land_detected landed == 0 | intervals |

Time: microseconds since boot -> s from the log's start (``start_timestamp``). Phases by nav_state: ``entry``
(takeoff, nav 17), ``tracking`` (offboard 14, mission 3, position 2, altitude 1, manual 0, acro 10, stabilized
15), ``hold`` (loiter 4, RTL 5, land 18, precision land 20, descend 12): consecutive states of one kind merged,
armed only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pyulog import ULog

from gameflight.config.files import BoundedReadError, check_bounded, max_log_bytes
from gameflight.core.quat import yaw_of
from gameflight.errors import InputError
from gameflight.frames import frd_to_flu, ned_to_enu, q_ned_frd_to_enu_flu, yaw_ned_to_enu
from gameflight.logs.record import FlightRecord, Interval, Series

__all__ = ["read_ulog", "NAV_STATE_NAMES"]

#: PX4 vehicle_status.nav_state names (msg/VehicleStatus.msg)
NAV_STATE_NAMES = {
    0: "MANUAL",
    1: "ALTCTL",
    2: "POSCTL",
    3: "AUTO.MISSION",
    4: "AUTO.LOITER",
    5: "AUTO.RTL",
    10: "ACRO",
    12: "DESCEND",
    13: "TERMINATION",
    14: "OFFBOARD",
    15: "STAB",
    17: "AUTO.TAKEOFF",
    18: "AUTO.LAND",
    19: "AUTO.FOLLOW_TARGET",
    20: "AUTO.PRECLAND",
    21: "ORBIT",
    22: "AUTO.VTOL_TAKEOFF",
}
_PHASE_OF_NAV = {17: "entry", 22: "entry"}
_PHASE_OF_NAV.update({n: "tracking" for n in (0, 1, 2, 3, 10, 14, 15, 19, 21)})
_PHASE_OF_NAV.update({n: "hold" for n in (4, 5, 12, 13, 18, 20)})

_TOPICS = [
    "vehicle_local_position",
    "vehicle_attitude",
    "vehicle_local_position_setpoint",
    "trajectory_setpoint",
    "vehicle_rates_setpoint",
    "vehicle_angular_velocity",
    "vehicle_thrust_setpoint",
    "actuator_controls_0",
    "hover_thrust_estimate",
    "actuator_outputs",
    "actuator_motors",
    "vehicle_status",
    "control_allocator_status",
    "vehicle_land_detected",
]


def _data(ulog: ULog, name: str):
    try:
        return ulog.get_dataset(name).data
    except (KeyError, IndexError, ValueError):
        return None


def _stack(d: dict, *names: str) -> np.ndarray:
    return np.column_stack([np.asarray(d[n], float) for n in names])


def read_ulog(path: Path) -> FlightRecord:
    """Read a PX4 ULog (module docstring); InputError for a file pyulog cannot parse."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"no such log file: {path}")
    try:  # before pyulog opens it: a FIFO hung it, a sparse 3 GB file kept it parsing zeros
        check_bounded(path, max_log_bytes("ulog"), "ULog")
    except BoundedReadError as exc:
        raise InputError(f"{path}: {exc.message}") from None
    try:
        ulog = ULog(str(path), _TOPICS)
    except Exception as exc:  # pyulog raises bare exceptions on a corrupt file
        raise InputError(f"{path}: not a readable ULog ({type(exc).__name__}: {exc})") from None
    t0 = ulog.start_timestamp

    def ts(d, key="timestamp"):
        return (np.asarray(d[key], dtype=np.float64) - t0) * 1e-6

    params = dict(ulog.initial_parameters)
    rec = FlightRecord(source="ulog", path=path, g_m_s2=9.80665, parameters=params)
    rec.meta = {
        "sys_name": ulog.msg_info_dict.get("sys_name"),
        "ver_hw": ulog.msg_info_dict.get("ver_hw"),
        "duration_s": (ulog.last_timestamp - t0) * 1e-6,
        "changed_parameters": [(float((t - t0) * 1e-6), n, float(v)) for t, n, v in ulog.changed_parameters],
    }
    lp = _data(ulog, "vehicle_local_position")
    if lp is not None:
        t = ts(lp)
        rec.position = Series(t, ned_to_enu(_stack(lp, "x", "y", "z")))
        if "az" in lp:
            rec.a_up = Series(t, -np.asarray(lp["az"], float))
    else:
        rec.notes.append("no vehicle_local_position: no path, no vertical acceleration")
    att = _data(ulog, "vehicle_attitude")
    if att is not None:
        q = q_ned_frd_to_enu_flu(_stack(att, "q[0]", "q[1]", "q[2]", "q[3]"))
        t = ts(att)
        rec.yaw = Series(t, yaw_of(q))
        rec.tilt_cos = Series(t, 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2))
    sp = _data(ulog, "vehicle_local_position_setpoint")
    if sp is None:
        sp = _data(ulog, "trajectory_setpoint")
        if sp is not None and "position[0]" in sp:
            sp = {"timestamp": sp["timestamp"], "x": sp["position[0]"], "y": sp["position[1]"],
                  "z": sp["position[2]"], "yaw": sp["yaw"]}  # fmt: skip
    if sp is not None and rec.position is not None:
        ref = ned_to_enu(_stack(sp, "x", "y", "z"))
        tsp = ts(sp)
        ok = np.isfinite(ref).all(axis=1)
        if ok.sum() >= 2:
            tp = rec.position.t_s
            vals = np.column_stack([np.interp(tp, tsp[ok], ref[ok, i], left=np.nan, right=np.nan) for i in range(3)])
            rec.position_ref = Series(tp, vals)
            if rec.yaw is not None and "yaw" in sp:
                yaw_sp = yaw_ned_to_enu(np.asarray(sp["yaw"], float))
                good = np.isfinite(yaw_sp)
                if good.sum() >= 2:
                    idx = np.clip(np.searchsorted(tsp[good], rec.yaw.t_s, side="right") - 1, 0, good.sum() - 1)
                    yr = yaw_sp[good][idx]
                    yr[rec.yaw.t_s < tsp[good][0]] = np.nan
                    rec.yaw_ref = Series(rec.yaw.t_s, yr)
    else:
        rec.notes.append("no position setpoint topic: no reference, no tracking error")
    rs = _data(ulog, "vehicle_rates_setpoint")
    if rs is not None:
        rec.rates_cmd = Series(ts(rs), frd_to_flu(_stack(rs, "roll", "pitch", "yaw")))
    av = _data(ulog, "vehicle_angular_velocity")
    if av is not None:
        key = "timestamp_sample" if "timestamp_sample" in av else "timestamp"
        rec.rates_meas = Series(ts(av, key), frd_to_flu(_stack(av, "xyz[0]", "xyz[1]", "xyz[2]")))
    else:
        rec.notes.append("no vehicle_angular_velocity: no measured body rates")
    th = _data(ulog, "vehicle_thrust_setpoint")
    if th is not None:
        rec.thrust_sent = Series(ts(th), -np.asarray(th["xyz[2]"], float))
    elif rs is not None and "thrust_body[2]" in rs:
        rec.thrust_sent = Series(ts(rs), -np.asarray(rs["thrust_body[2]"], float))
    else:
        ac = _data(ulog, "actuator_controls_0")
        if ac is not None:
            rec.thrust_sent = Series(ts(ac), np.asarray(ac["control[3]"], float))
    if rec.thrust_sent is not None:
        v = rec.thrust_sent.values
        ok = np.isfinite(v)
        rec.thrust_sent = Series(rec.thrust_sent.t_s[ok], v[ok])
    hte = _data(ulog, "hover_thrust_estimate")
    if hte is not None:
        valid = np.asarray(hte.get("valid", np.ones(len(hte["timestamp"]))), float) > 0.5
        ht = np.asarray(hte["hover_thrust"], float)
        ok = valid & np.isfinite(ht)
        if ok.any():
            rec.hover_estimate = Series(ts(hte)[ok], ht[ok])
    elif "MPC_THR_HOVER" in params:
        rec.notes.append(f"no hover_thrust_estimate; MPC_THR_HOVER = {params['MPC_THR_HOVER']:.3g}")
    ao = _data(ulog, "actuator_outputs")
    if ao is not None:
        rec.motor_signal = _motor_signal(ao, ts(ao), params, rec.notes)
    cas = _data(ulog, "control_allocator_status")
    if cas is not None and "unallocated_thrust[2]" in cas:
        flag = (np.abs(np.asarray(cas["unallocated_thrust[2]"], float)) > 1e-3).astype(float)
        rec.saturation = Series(ts(cas), flag[:, None])
        rec.saturation_names = ("thrust unallocated",)
    if rec.rates_cmd is not None and len(rec.rates_cmd) > 1:
        rec.loop_period = Series(rec.rates_cmd.t_s[1:], np.diff(rec.rates_cmd.t_s))
    ld = _data(ulog, "vehicle_land_detected")
    if ld is not None:
        t_ld = ts(ld)
        air = np.asarray(ld["landed"], int) == 0
        t_end = float(rec.meta["duration_s"])
        start = None
        for i, a in enumerate(list(air) + [False]):
            if a and start is None:
                start = i
            elif not a and start is not None:
                rec.in_air.append(Interval(float(t_ld[start]), float(t_ld[i]) if i < len(t_ld) else t_end, "in air"))
                start = None
    vs = _data(ulog, "vehicle_status")
    if vs is not None:
        _timeline(rec, ts(vs), vs)
    return rec


def _motor_signal(ao: dict, t: np.ndarray, params: dict, notes: list) -> Series | None:
    n = int(np.max(ao["noutputs"])) if "noutputs" in ao else 4
    n = min(max(n, 1), 16)
    cols = [f"output[{i}]" for i in range(n) if f"output[{i}]" in ao]
    raw = np.column_stack([np.asarray(ao[c], float) for c in cols])
    active = (np.nanmax(raw, axis=0) > 0) & (np.nanstd(raw, axis=0) > 0)  # the motors: outputs that move
    if not active.any():
        return None
    raw = raw[:, active]
    lo = np.array([params.get(f"PWM_MAIN_MIN{i + 1}", np.nan) for i in range(raw.shape[1])], float)
    hi = np.array([params.get(f"PWM_MAIN_MAX{i + 1}", np.nan) for i in range(raw.shape[1])], float)
    peak = float(np.nanmax(raw))
    if np.isfinite(lo).all() and np.isfinite(hi).all() and (hi > lo).all() and peak > 2.0:
        how = "PWM_MAIN_MIN/MAX"
    elif peak <= 1.0 + 1e-6:
        lo, hi, how = np.zeros(raw.shape[1]), np.ones(raw.shape[1]), "already 0..1"
    elif 800.0 <= peak <= 2200.0:
        lo, hi, how = np.full(raw.shape[1], 1000.0), np.full(raw.shape[1], 2000.0), "assumed PWM 1000..2000 us"
    else:
        lo, hi, how = np.zeros(raw.shape[1]), np.full(raw.shape[1], 1000.0), "assumed 0..1000"
    s = np.clip((raw - lo) / (hi - lo), 0.0, 1.0).mean(axis=1)
    notes.append(f"motor signal from actuator_outputs ({raw.shape[1]} outputs, {how})")
    return Series(t, s)


def _timeline(rec: FlightRecord, t: np.ndarray, vs: dict) -> None:
    nav = np.asarray(vs["nav_state"], int)
    arm = np.asarray(vs["arming_state"], int) == 2
    fs = np.asarray(vs.get("failsafe", np.zeros(len(t))), int) != 0
    t_end = float(rec.meta.get("duration_s", t[-1] if len(t) else 0.0))

    def runs(values):
        out = []
        start = 0
        for i in range(1, len(values) + 1):
            if i == len(values) or values[i] != values[start]:
                out.append((float(t[start]), float(t[i]) if i < len(values) else t_end, values[start]))
                start = i
        return out

    rec.modes = [Interval(a, b, NAV_STATE_NAMES.get(int(v), f"nav_state {int(v)}")) for a, b, v in runs(list(nav))]
    rec.armed = [Interval(a, b, "armed") for a, b, v in runs(list(arm)) if v]
    rec.failsafes = [Interval(a, b, "failsafe") for a, b, v in runs(list(fs)) if v]
    phase = [(_PHASE_OF_NAV.get(int(n), "other") if a else "disarmed") for n, a in zip(nav, arm)]
    rec.phases = [Interval(a, b, str(v)) for a, b, v in runs(phase) if v in ("entry", "tracking", "hold")]
