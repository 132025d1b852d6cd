"""A PX4-like ULog generated from a ``sitl`` flight with known truth (the logs PX4 would write of that flight).

Generated, not recorded: the vehicle is gameflight's SITL plant; what is PX4 about it is the file (the ULog
format, PX4's topic and field names, NED / FRD frames, microsecond timestamps since boot, the default log
intervals of ``logged_topics.cpp`` for the default topics and the high-rate profile for rates and thrust,
a trailing ``_padding0`` field, two ``battery_status`` instances, a parameter change mid-log, the
PX4 semantics of ``actuator_outputs``). Two truths are put in that the sitl plant has not:

- a thrust curve: ``actuator_outputs`` is the motor signal ``s`` PX4 computes from the thrust setpoint ``T``
  by inverting ``T = k s^2 + (1 - k) s`` with ``k = THR_MDL_FAC`` (written as a parameter, and true);
- a delay of the rate loop: ``vehicle_angular_velocity.timestamp_sample`` is the sitl tick plus ``delay_s``
  (the measured rate at ``t + L`` is the lag's output at ``t``: a pure delay of L in front of the lag).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gameflight.frames import enu_to_ned, flu_to_frd, q_enu_flu_to_ned_frd, yaw_enu_to_ned
from gameflight.sim.log import FlightLog

from .ulog_writer import Topic, write_ulog

__all__ = ["ulog_from_sitl_log", "motor_signal"]

BOOT_US = 10_000_000  #: the flight's t = 0 is 10 s after boot


def motor_signal(thrust: np.ndarray, k: float) -> np.ndarray:
    """PX4's inverse of ``T = k s^2 + (1 - k) s`` (FunctionMotors::updateValues), for 0 < k <= 1; s = T for k = 0."""
    t = np.asarray(thrust, float)
    if k <= 1e-6:
        return t
    a, b = k, 1.0 - k
    return -b / (2 * a) + np.sqrt(b * b / (4 * a * a) + t / a)


def ulog_from_sitl_log(log: FlightLog, path: Path, *, thr_mdl_fac: float = 0.4, delay_s: float = 0.01) -> Path:
    """Write the ULog of a sitl log (read with :func:`gameflight.sim.log.read_log`; the throttle path must have
    flown: ``thrust_norm`` finite). Returns the path."""
    t = log["t"]
    us = (BOOT_US + np.round(t * 1e6)).astype(np.int64)
    n = len(t)
    dt = float(np.median(np.diff(t)))
    every = lambda interval_s: max(1, int(round(interval_s / dt)))  # noqa: E731

    p_ned = enu_to_ned(log.stack("x", "y", "z"))
    v_ned = enu_to_ned(log.stack("vx", "vy", "vz"))
    a_up = np.nan_to_num(log["a_up"], nan=float(log["a_up"][-2]))
    q_ned = q_enu_flu_to_ned_frd(log.stack("qw", "qx", "qy", "qz"))
    ref_ned = enu_to_ned(log.stack("x_ref", "y_ref", "z_ref"))
    yaw_ref_ned = yaw_enu_to_ned(log["yaw_ref"])
    w_cmd = flu_to_frd(log.stack("wx", "wy", "wz"))
    w_meas = flu_to_frd(log.stack("wx_meas", "wy_meas", "wz_meas"))
    thrust = log["thrust_norm"]
    hover_est = log["hover_throttle_est"]
    s = motor_signal(thrust, thr_mdl_fac)

    lpos = Topic(
        "vehicle_local_position",
        [("float", f, 1) for f in ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az")]
        + [("bool", "xy_valid", 1), ("bool", "z_valid", 1), ("uint8_t", "_padding0", 2)],
    )
    for k in range(0, n, every(0.1)):
        lpos.rows.append((us[k], [*p_ned[k], *v_ned[k], 0.0, 0.0, -a_up[k], 1, 1, 0, 0]))
    att = Topic("vehicle_attitude", [("uint64_t", "timestamp_sample", 1), ("float", "q", 4)])
    for k in range(0, n, every(0.05)):
        att.rows.append((us[k], [us[k], *q_ned[k]]))
    lsp = Topic("vehicle_local_position_setpoint", [("float", f, 1) for f in ("x", "y", "z", "yaw")])
    for k in range(0, n, every(0.1)):
        lsp.rows.append((us[k], [*ref_ned[k], yaw_ref_ned[k]]))
    rsp = Topic(
        "vehicle_rates_setpoint",
        [("float", "roll", 1), ("float", "pitch", 1), ("float", "yaw", 1), ("float", "thrust_body", 3)]
        + [("bool", "reset_integral", 1), ("uint8_t", "_padding0", 7)],
    )
    thr_sp = Topic("vehicle_thrust_setpoint", [("uint64_t", "timestamp_sample", 1), ("float", "xyz", 3)])
    for k in range(n):
        rsp.rows.append((us[k], [*w_cmd[k], 0.0, 0.0, -thrust[k], 0] + [0] * 7))
        thr_sp.rows.append((us[k], [us[k], 0.0, 0.0, -thrust[k]]))
    av = Topic("vehicle_angular_velocity", [("uint64_t", "timestamp_sample", 1), ("float", "xyz", 3)])
    shift = int(round(delay_s * 1e6))
    for k in range(n):
        av.rows.append((us[k] + shift, [us[k] + shift, *w_meas[k]]))
    hte = Topic(
        "hover_thrust_estimate",
        [("uint64_t", "timestamp_sample", 1), ("float", "hover_thrust", 1), ("float", "hover_thrust_var", 1)]
        + [("bool", "valid", 1), ("uint8_t", "_padding0", 3)],
    )
    for k in range(0, n, every(0.1)):
        hte.rows.append((us[k], [us[k], hover_est[k], 1e-4, 1 if t[k] > 2.0 else 0, 0, 0, 0]))
    ao = Topic("actuator_outputs", [("uint32_t", "noutputs", 1), ("float", "output", 16)])
    for k in range(0, n, every(0.1)):
        ao.rows.append((us[k], [16] + [1000.0 + 1000.0 * s[k]] * 4 + [0.0] * 12))
    end_us = int(us[-1])
    horizon_us = BOOT_US + int(round(float(log.meta.get("horizon_s", t[-1])) * 1e6))
    status = Topic(
        "vehicle_status",
        [("uint8_t", "nav_state", 1), ("uint8_t", "arming_state", 1), ("bool", "failsafe", 1)]
        + [("uint8_t", "_padding0", 5)],
    )
    status.rows += [
        (BOOT_US - 2_000_000, [4, 1, 0] + [0] * 5),
        (BOOT_US - 1_000_000, [4, 2, 0] + [0] * 5),
        (BOOT_US, [14, 2, 0] + [0] * 5),
        (min(horizon_us, end_us), [4, 2, 0] + [0] * 5),
    ]
    land = Topic("vehicle_land_detected", [("bool", "landed", 1), ("uint8_t", "_padding0", 7)])
    airborne = log["z"] > 0.05
    for k in range(0, n, every(1.0)):
        land.rows.append((us[k], [0 if airborne[k] else 1] + [0] * 7))
    batteries = []
    for inst, volts in ((0, 16.2), (1, 0.0)):
        b = Topic("battery_status", [("float", "voltage_v", 1), ("float", "remaining", 1), ("float", "scale", 1)])
        b.multi_id = inst
        for k in range(0, n, every(0.2)):
            b.rows.append((us[k], [volts - (0.3 * t[k] / t[-1] if volts else 0.0), 1.0 - 0.01 * t[k], 1.0]))
        batteries.append(b)
    params = {
        "THR_MDL_FAC": float(thr_mdl_fac),
        "MPC_THR_HOVER": 0.35,
        "MPC_USE_HTE": 1,
        "SDLOG_PROFILE": 17,
        "IMU_GYRO_RATEMAX": int(round(1.0 / dt)),
        "MC_BAT_SCALE_EN": 0,
    }
    for i in range(1, 5):
        params[f"PWM_MAIN_MIN{i}"] = 1000
        params[f"PWM_MAIN_MAX{i}"] = 2000
    topics = [lpos, att, lsp, rsp, thr_sp, av, hte, ao, status, land, *batteries]
    return write_ulog(
        path,
        topics,
        start_us=BOOT_US - 3_000_000,
        info={"sys_name": "PX4", "ver_hw": "GAMEFLIGHT_SITL_GENERATED", "ver_sw_release": 0x010F0000},
        params=params,
        param_changes=[(BOOT_US + 5_000_000, "MPC_THR_HOVER", float(hover_est[n // 2]))],
        text=[
            (BOOT_US, 6, "[commander] Armed by external command"),
            (end_us, 6, "generated from a gameflight sitl log"),
        ],
    )
