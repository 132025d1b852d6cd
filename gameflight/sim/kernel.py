"""The compiled engine: B closed-loop SITL flights of one schedule stepped together (numba).

This is :func:`gameflight.sim.reference.simulate_reference` (the per-flight Python path) written once
more, in numba's subset of Python, for arrays of flights: the same operations in the same order, so
that the two agree to rounding (tests/test_batch.py pins 1e-9 on every shipped mission). Each
controller tick k (``t_k = k dt``) and each flight b:

1. the measurement: the true state, or with sensors the plant stepped to each mocap sample time
   ``j / mocap_rate_hz <= t_k`` (:mod:`gameflight.sim.sensors`: noise, latency, the Savitzky-Golay
   velocity of :mod:`gameflight.core.estimation`) and then to t_k;
2. the throttle path's measurement (:class:`gameflight.core.thrust_map.ThrustMap.measure` with the
   hover-thrust Kalman filter of :mod:`gameflight.core.hover_thrust`);
3. the command: for the game (eq. 23) ``u = U*(t) - K(t) e_a`` with K(t), X*(t), U*(t) interpolated
   once per tick for the whole batch (the gains are the schedule's, shared by every flight), the
   integral block's anti-windup (clamp, conditional integration, integral separation), the rate-lag
   block fed the plant's actual body rates, and past t_f the end hold of :mod:`gameflight.core.hold`;
   with a flight's disturbance observer
   (:mod:`gameflight.core.disturbance_observer`, per flight: its state in ``ctrl``, its parameters in ``fp``)
   first the observer stepped with the measured velocity, then the nominal X*, U* (and omega*) shifted by
   its estimate, the command reported to it afterwards; or a baseline of :mod:`gameflight.core.baselines`;
4. the throttle path (``throttle = h_est tau / g`` clipped, ``tau_true = g throttle / h_true(t)``), the
   plant's clip and the saturation flags, ``note_clipped`` (the integral's anti-windup; the observer
   skips a clipped interval);
5. the plant (:mod:`gameflight.sim.plant`): the command held, ``ceil(dt physics_rate_hz)`` RK4
   substeps of eq. (1) (:mod:`gameflight.core.dynamics`) with the actuator lags, the quaternion
   renormalised and the ground applied after each substep.

The disturbance reaches the kernel as coefficients of the families of
:class:`~gameflight.core.dynamics.DragForm`, :class:`~gameflight.core.dynamics.ForceForm` and
:class:`~gameflight.core.dynamics.OscillationForm` plus the thrust and rate biases (packed by
:mod:`gameflight.sim.batch`). Random numbers (gusts, sensor noise) are drawn beforehand, in Python,
from each flight's Generator in the order the per-flight path draws them.

Why numba: at B = 1 (``gameflight sitl``) a tick costs a few microseconds compiled, against tens of
microseconds for the per-tick numpy calls; the engine's targets (200x real time for one flight, 1000
flights of 16 s in under a minute on 2 cores) cannot be met with numpy at small B. ``cache=True``:
the machine code is compiled once per environment (about a minute, see docs/architecture.md) and
loaded from ``__pycache__`` afterwards.

The kernel is resumable: :func:`run_ticks` flies ticks ``[k0, k1)`` and keeps every state in the
arrays it is given, so the caller can report progress between calls.
"""

from __future__ import annotations

import math
import os

import numpy as np
from numba import njit

__all__ = [
    "run_ticks",
    "N_GAINS",
    "CTRL_CASCADE",
    "N_F",
    "N_I",
    "N_CTRL",
    "N_EST",
    "N_SENS",
    "CTRL_GAME",
    "CTRL_GEOMETRIC",
]

CTRL_GAME = 0
CTRL_GEOMETRIC = 1
CTRL_CASCADE = 2


# columns of the per-flight float parameters (B, N_F)
F_PHYS_HZ = 0
F_T_W = 1
F_T_T = 2
F_GROUND = 3
F_TAU_LO = 4
F_TAU_HI = 5
F_HAS_TAU_LIM = 6
F_RX = 7
F_RY = 8
F_RZ = 9
F_HAS_RATE_LIM = 10
F_THRUST_BIAS = 11
F_BX = 12
F_BY = 13
F_BZ = 14
F_FX = 15
F_FY = 16
F_FZ = 17
F_PATH_ON = 18
F_HOVER0 = 19
F_SAG = 20
F_THR_MIN = 21
F_THR_MAX = 22
F_EST_ON = 23
F_MAP_SEED = 24
F_MAP_G = 25
F_MIN_HEIGHT = 26
F_HT_NOISE = 27
F_ACC_GATE = 28
F_VXY_THR = 29
F_VZ_THR = 30
F_EST_G = 31
F_ACC_VAR_MIN = 32
F_ACC_VAR_MAX = 33
F_ADAPTIVE = 34
F_NOISE_TC = 35
F_LPF_TC = 36
F_RECOVERY_RATIO = 37
F_RECOVERY_FACTOR = 38
F_VAR_MIN = 39
F_VAR_MAX = 40
F_VALID_VAR = 41
F_VALID_HYST = 42
F_CONVERGE_TIMEOUT = 43
F_DT_MIN = 44
F_DT_MAX = 45
F_BOUND_TOL = 46
F_TH_MIN = 47
F_TH_MAX = 48
F_SENS_ON = 49
F_PERIOD = 50
F_LATENCY = 51
F_POSE_NOISE = 52
F_ATT_NOISE = 53
F_VEL_NOISE = 54
F_VFP = 55
F_T_WY = 56  # the rate lag of body y and z (F_T_W: body x)
F_T_WZ = 57
F_OBS_ON = 58  # the disturbance observer (core.disturbance_observer): on, w, w**3, limit, g, min height, max step
F_OBS_W = 59
F_OBS_W3 = 60
F_OBS_LIM = 61
F_OBS_G = 62
F_OBS_MIN_H = 63
F_OBS_MAX_STEP = 64
N_F = 65


# columns of the per-flight int parameters (B, N_I)
I_N_TICKS = 0
I_MAP_WINDOW = 1
I_SG_WINDOW = 2
I_SG_POLY = 3
I_KEEP = 4
I_N_DRAG = 5
I_N_OSC = 6
N_I = 7

# controller state (B, N_CTRL): xi (3), xi_before (3), has_before, frozen count; cascade: integral (3),
# last_t, has_last, last_v (3); the game's disturbance observer: d_hat (3), d_dot_hat (3), v_hat (3), has v_hat,
# the last command sent (t, tau, q (4)), has it, skip the next interval, intervals integrated; the integral
# separation count
C_XI = 0
C_XIB = 3
C_HAS_XIB = 6
C_FROZEN = 7
C_INT = 8
C_LAST_T = 11
C_HAS_LAST = 12
C_LAST_V = 13
C_OB_D = 16
C_OB_DD = 19
C_OB_VH = 22
C_OB_HAS_VH = 25
C_OB_T = 26
C_OB_TAU = 27
C_OB_Q = 28
C_OB_HAS_LAST = 32
C_OB_SKIP = 33
C_OB_UPDATES = 34
C_SEPARATED = 35  # ticks the integral was not integrated for ||e_p|| > integral_engage
N_CTRL = 36

# estimator and thrust-map state (B, N_EST)
E_TH = 0
E_VAR = 1
E_ACC_VAR = 2
E_RES_LPF = 3
E_SR_LPF = 4
E_RUN = 5
E_VALID_SINCE = 6  # nan: None
E_VALID = 7
E_EVER_VALID = 8
E_LAST_RATIO = 9
E_LAST_MEAS_T = 10  # nan: None
E_FIRST_MEAS_T = 11  # nan: None
E_TTV = 12  # nan: None
E_MEAS = 13
E_WIN_N = 14  # samples in the acceleration window
E_SENT_N = 15  # throttles recorded (ring of S_SENT)
N_EST = 16

# sensor state (B, N_SENS)
S_J = 0  # next mocap sample index
S_NOISE_I = 1  # next noise row
S_N = 2  # samples held (ring of KEEP)
S_SG_N = 3  # samples in the Savitzky-Golay window
S_T_FED = 4  # nan: None
S_VX = 5
S_HAS_CMD = 8
S_CMD = 9  # last command (tau, wx, wy, wz), clipped
N_SENS = 13

_NAN = math.nan


@njit(cache=True)
def _gusts_start(t, h2, gust, ngust, nd, gsc, out):
    """At the start of a plant step (time t, half substep h2): each gust mode's (sin, cos) of its phase
    omega t + phi and of its half-substep advance omega h2 into gsc (4, ND, 3, K); out[i, axis] = the gust
    velocity of drag term i at t (m/s, world): sum_m amp sin(omega t + phi)."""
    for i in range(nd):
        for axis in range(3):
            total = 0.0
            for m in range(ngust[i]):
                om = gust[i, axis, m, 1]
                s0 = math.sin(om * t + gust[i, axis, m, 2])
                gsc[0, i, axis, m] = s0
                gsc[1, i, axis, m] = math.cos(om * t + gust[i, axis, m, 2])
                gsc[2, i, axis, m] = math.sin(om * h2)
                gsc[3, i, axis, m] = math.cos(om * h2)
                total += gust[i, axis, m, 0] * s0
            out[i, axis] = total


@njit(cache=True)
def _gusts_advance(gust, ngust, nd, gsc, half, full):
    """One substep on: the gust velocities at t + h/2 into half, at t + h into full (the phases rotated by
    omega h/2 twice: sin(a + d) = sin a cos d + cos a sin d; exact to rounding, re-anchored every plant step)."""
    for i in range(nd):
        for axis in range(3):
            th = 0.0
            tf = 0.0
            for m in range(ngust[i]):
                sa, ca = gsc[0, i, axis, m], gsc[1, i, axis, m]
                sd, cd = gsc[2, i, axis, m], gsc[3, i, axis, m]
                sh = sa * cd + ca * sd
                ch = ca * cd - sa * sd
                sf = sh * cd + ch * sd
                cf = ch * cd - sh * sd
                gsc[0, i, axis, m] = sf
                gsc[1, i, axis, m] = cf
                amp = gust[i, axis, m, 0]
                th += amp * sh
                tf += amp * sf
            half[i, axis] = th
            full[i, axis] = tf


@njit(cache=True)
def _rhs(t, vx, vy, vz, qw, qx, qy, qz, tau, wx, wy, wz, g, fp, drag, gw, nd, osc, no):
    """Eq. (1b), (1c) with the packed terms: (ax, ay, az, qw', qx', qy', qz') (dynamics.Dynamics.rhs).

    ``gw`` (ND, 3): each drag term's gust velocity at t (:func:`_gusts`: the stages at t + h/2 share it, and
    the last stage's is the next substep's first)."""
    tau = tau + fp[F_THRUST_BIAS]
    ox = 0.5 * (wx + fp[F_BX])
    oy = 0.5 * (wy + fp[F_BY])
    oz = 0.5 * (wz + fp[F_BZ])
    ax = tau * (2.0 * (qx * qz + qw * qy))
    ay = tau * (2.0 * (qy * qz - qw * qx))
    az = tau * (qw * qw - qx * qx - qy * qy + qz * qz) - g
    for i in range(nd):
        ux = vx - drag[i, 3] - gw[i, 0]
        uy = vy - drag[i, 4] - gw[i, 1]
        uz = vz - drag[i, 5] - gw[i, 2]
        r00 = qw * qw + qx * qx - qy * qy - qz * qz
        r01 = 2.0 * (qx * qy - qw * qz)
        r02 = 2.0 * (qx * qz + qw * qy)
        r10 = 2.0 * (qx * qy + qw * qz)
        r11 = qw * qw - qx * qx + qy * qy - qz * qz
        r12 = 2.0 * (qy * qz - qw * qx)
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = qw * qw - qx * qx - qy * qy + qz * qz
        b0 = drag[i, 0] * (r00 * ux + r10 * uy + r20 * uz)
        b1 = drag[i, 1] * (r01 * ux + r11 * uy + r21 * uz)
        b2 = drag[i, 2] * (r02 * ux + r12 * uy + r22 * uz)
        ax += -(r00 * b0 + r01 * b1 + r02 * b2)
        ay += -(r10 * b0 + r11 * b1 + r12 * b2)
        az += -(r20 * b0 + r21 * b1 + r22 * b2)
    if fp[F_FX] != 0.0 or fp[F_FY] != 0.0 or fp[F_FZ] != 0.0:
        ax += fp[F_FX]
        ay += fp[F_FY]
        az += fp[F_FZ]
    for i in range(no):
        s = math.sin(osc[i, 3] * t + osc[i, 4])
        ax += osc[i, 0] * s
        ay += osc[i, 1] * s
        az += osc[i, 2] * s
    return (
        ax,
        ay,
        az,
        -qx * ox - qy * oy - qz * oz,
        qw * ox - qz * oy + qy * oz,
        qz * ox + qw * oy - qx * oz,
        -qy * ox + qx * oy + qw * oz,
    )


@njit(cache=True)
def _plant_step(x, pt, b, tau_c, wxc, wyc, wzc, dt, g, fp, drag, gust, ngust, nd, osc, no, gbuf, gsc):
    """Plant.step for flight b: the clipped command held for dt, RK4 substeps (plant.Plant._rk4)."""
    if not dt > 0.0:
        return
    n = max(1, math.ceil(dt * fp[F_PHYS_HZ] - 1e-9))
    h = dt / n
    t_wx, t_wy, t_wz = fp[F_T_W], fp[F_T_WY], fp[F_T_WZ]
    t_t = fp[F_T_T]
    lag_w = t_wx > 0.0 or t_wy > 0.0 or t_wz > 0.0
    lag_t = t_t > 0.0
    # per axis; an axis without a lag has inv 0 and starts at its command, so it stays there
    inv_x = 1.0 / t_wx if t_wx > 0.0 else 0.0
    inv_y = 1.0 / t_wy if t_wy > 0.0 else 0.0
    inv_z = 1.0 / t_wz if t_wz > 0.0 else 0.0
    inv_t = 1.0 / t_t if lag_t else 0.0
    ground = fp[F_GROUND] != 0.0
    px, py, pz = x[b, 0], x[b, 1], x[b, 2]
    vx, vy, vz = x[b, 3], x[b, 4], x[b, 5]
    qw, qx, qy, qz = x[b, 6], x[b, 7], x[b, 8], x[b, 9]
    wx, wy, wz, ta = x[b, 10], x[b, 11], x[b, 12], x[b, 13]
    if not t_wx > 0.0:
        wx = wxc
    if not t_wy > 0.0:
        wy = wyc
    if not t_wz > 0.0:
        wz = wzc
    if not lag_t:
        ta = tau_c
    wx2 = wx3 = wx4 = wx
    wy2 = wy3 = wy4 = wy
    wz2 = wz3 = wz4 = wz
    ta2 = ta3 = ta4 = ta
    e1x = e1y = e1z = e2x = e2y = e2z = e3x = e3y = e3z = 0.0
    f1 = f2 = f3 = 0.0
    t = pt[b]
    h2 = 0.5 * h
    h6 = h / 6.0
    gusty = False
    for i in range(nd):
        gusty = gusty or ngust[i] > 0
    if gusty:
        _gusts_start(t, h2, gust, ngust, nd, gsc, gbuf[0])
    else:
        gbuf[:, :, :] = 0.0
    for _ in range(n):
        if gusty:
            _gusts_advance(gust, ngust, nd, gsc, gbuf[1], gbuf[2])
        if lag_w:
            e1x, e1y, e1z = (wxc - wx) * inv_x, (wyc - wy) * inv_y, (wzc - wz) * inv_z
            wx2, wy2, wz2 = wx + h2 * e1x, wy + h2 * e1y, wz + h2 * e1z
            e2x, e2y, e2z = (wxc - wx2) * inv_x, (wyc - wy2) * inv_y, (wzc - wz2) * inv_z
            wx3, wy3, wz3 = wx + h2 * e2x, wy + h2 * e2y, wz + h2 * e2z
            e3x, e3y, e3z = (wxc - wx3) * inv_x, (wyc - wy3) * inv_y, (wzc - wz3) * inv_z
            wx4, wy4, wz4 = wx + h * e3x, wy + h * e3y, wz + h * e3z
        if lag_t:
            f1 = (tau_c - ta) * inv_t
            ta2 = ta + h2 * f1
            f2 = (tau_c - ta2) * inv_t
            ta3 = ta + h2 * f2
            f3 = (tau_c - ta3) * inv_t
            ta4 = ta + h * f3
        a1x, a1y, a1z, d1w, d1x, d1y, d1z = _rhs(
            t, vx, vy, vz, qw, qx, qy, qz, ta, wx, wy, wz, g, fp, drag, gbuf[0], nd, osc, no
        )
        v2x, v2y, v2z = vx + h2 * a1x, vy + h2 * a1y, vz + h2 * a1z
        a2x, a2y, a2z, d2w, d2x, d2y, d2z = _rhs(
            t + h2,
            v2x,
            v2y,
            v2z,
            qw + h2 * d1w,
            qx + h2 * d1x,
            qy + h2 * d1y,
            qz + h2 * d1z,
            ta2,
            wx2,
            wy2,
            wz2,
            g,
            fp,
            drag,
            gbuf[1],
            nd,
            osc,
            no,
        )
        v3x, v3y, v3z = vx + h2 * a2x, vy + h2 * a2y, vz + h2 * a2z
        a3x, a3y, a3z, d3w, d3x, d3y, d3z = _rhs(
            t + h2,
            v3x,
            v3y,
            v3z,
            qw + h2 * d2w,
            qx + h2 * d2x,
            qy + h2 * d2y,
            qz + h2 * d2z,
            ta3,
            wx3,
            wy3,
            wz3,
            g,
            fp,
            drag,
            gbuf[1],
            nd,
            osc,
            no,
        )
        v4x, v4y, v4z = vx + h * a3x, vy + h * a3y, vz + h * a3z
        a4x, a4y, a4z, d4w, d4x, d4y, d4z = _rhs(
            t + h,
            v4x,
            v4y,
            v4z,
            qw + h * d3w,
            qx + h * d3x,
            qy + h * d3y,
            qz + h * d3z,
            ta4,
            wx4,
            wy4,
            wz4,
            g,
            fp,
            drag,
            gbuf[2],
            nd,
            osc,
            no,
        )
        px += h6 * (vx + 2.0 * (v2x + v3x) + v4x)
        py += h6 * (vy + 2.0 * (v2y + v3y) + v4y)
        pz += h6 * (vz + 2.0 * (v2z + v3z) + v4z)
        vx += h6 * (a1x + 2.0 * (a2x + a3x) + a4x)
        vy += h6 * (a1y + 2.0 * (a2y + a3y) + a4y)
        vz += h6 * (a1z + 2.0 * (a2z + a3z) + a4z)
        qw += h6 * (d1w + 2.0 * (d2w + d3w) + d4w)
        qx += h6 * (d1x + 2.0 * (d2x + d3x) + d4x)
        qy += h6 * (d1y + 2.0 * (d2y + d3y) + d4y)
        qz += h6 * (d1z + 2.0 * (d2z + d3z) + d4z)
        if lag_w:
            e4x, e4y, e4z = (wxc - wx4) * inv_x, (wyc - wy4) * inv_y, (wzc - wz4) * inv_z
            wx += h6 * (e1x + 2.0 * (e2x + e3x) + e4x)
            wy += h6 * (e1y + 2.0 * (e2y + e3y) + e4y)
            wz += h6 * (e1z + 2.0 * (e2z + e3z) + e4z)
        if lag_t:
            f4 = (tau_c - ta4) * inv_t
            ta += h6 * (f1 + 2.0 * (f2 + f3) + f4)
        if gusty:
            gbuf[0, :, :] = gbuf[2]
        qn = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw *= qn
        qx *= qn
        qy *= qn
        qz *= qn
        if ground and pz < 0.0:
            pz = 0.0
            if vz < 0.0:
                vz = 0.0
        t += h
    x[b, 0], x[b, 1], x[b, 2] = px, py, pz
    x[b, 3], x[b, 4], x[b, 5] = vx, vy, vz
    x[b, 6], x[b, 7], x[b, 8], x[b, 9] = qw, qx, qy, qz
    x[b, 10], x[b, 11], x[b, 12], x[b, 13] = wx, wy, wz, ta
    pt[b] = pt[b] + dt


@njit(cache=True)
def _clip(fp, tau, wx, wy, wz, flags):
    """Plant.clip: the command after the vehicle's limits; flags (5,) set per channel."""
    for i in range(5):
        flags[i] = False
    if fp[F_HAS_TAU_LIM] != 0.0:
        lo, hi = fp[F_TAU_LO], fp[F_TAU_HI]
        if tau < lo:
            tau = lo
            flags[0] = True
        elif tau > hi:
            tau = hi
            flags[1] = True
    if fp[F_HAS_RATE_LIM] != 0.0:
        rx, ry, rz = fp[F_RX], fp[F_RY], fp[F_RZ]
        if wx > rx or wx < -rx:
            wx = math.copysign(rx, wx)
            flags[2] = True
        if wy > ry or wy < -ry:
            wy = math.copysign(ry, wy)
            flags[3] = True
        if wz > rz or wz < -rz:
            wz = math.copysign(rz, wz)
            flags[4] = True
    return tau, wx, wy, wz


# ---------------------------------------------------------------------------------------- thrust map
@njit(cache=True)
def _est_status(fp, est, b):
    """STATUS_CODES of HoverThrustEstimator.status: 1 converging, 2 valid, 3/4 pinned low/high, 5 never."""
    th = est[b, E_TH]
    if th <= fp[F_TH_MIN] + fp[F_BOUND_TOL]:
        return 3
    if th >= fp[F_TH_MAX] - fp[F_BOUND_TOL]:
        return 4
    if est[b, E_VALID] != 0.0:
        return 2
    if est[b, E_RUN] >= fp[F_CONVERGE_TIMEOUT] and est[b, E_EVER_VALID] == 0.0:
        return 5
    return 1


@njit(cache=True)
def _est_update(fp, est, b, dt, thrust_up, acc_up, v_xy, v_z):
    """HoverThrustEstimator.update; returns whether the step ran."""
    if not (fp[F_DT_MIN] < dt < fp[F_DT_MAX]) or not (math.isfinite(thrust_up) and math.isfinite(acc_up)):
        return False
    g = fp[F_EST_G]
    var_min, var_max = fp[F_VAR_MIN], fp[F_VAR_MAX]
    est[b, E_RUN] += dt
    est[b, E_VAR] = min(max(est[b, E_VAR] + (fp[F_HT_NOISE] * dt) ** 2, var_min), var_max)
    th = est[b, E_TH]
    p = est[b, E_VAR]
    hh = -g * thrust_up / (th * th)
    s = max(1.0, abs(v_z) - fp[F_VZ_THR] + 1.0, abs(v_xy) - fp[F_VXY_THR] + 1.0)
    r_noise = est[b, E_ACC_VAR] * s * s
    innov_var = max(hh * hh * p + r_noise, r_noise)
    innov = acc_up - (g * thrust_up / th - g)
    gain = p * hh / innov_var
    ratio = innov * innov / (fp[F_ACC_GATE] ** 2 * innov_var)
    residual = innov
    if ratio < 1.0:
        est[b, E_TH] = min(max(th + gain * innov, fp[F_TH_MIN]), fp[F_TH_MAX])
        est[b, E_VAR] = min(max(p - gain * hh * p, var_min), var_max)
        residual = acc_up - (g * thrust_up / est[b, E_TH] - g)
    elif abs(est[b, E_SR_LPF]) > fp[F_RECOVERY_RATIO]:
        est[b, E_VAR] = min(max(p + fp[F_RECOVERY_FACTOR] * (fp[F_HT_NOISE] * dt) ** 2, var_min), var_max)
    a_lpf = dt / (fp[F_LPF_TC] + dt)
    signed = math.copysign(min(ratio, 1.0), innov)
    est[b, E_SR_LPF] += a_lpf * (signed - est[b, E_SR_LPF])
    est[b, E_RES_LPF] += a_lpf * (residual - est[b, E_RES_LPF])
    if fp[F_ADAPTIVE] != 0.0:
        a_r = dt / (fp[F_NOISE_TC] + dt)
        res_nb = residual - est[b, E_RES_LPF]
        target = res_nb * res_nb + hh * hh * est[b, E_VAR]
        est[b, E_ACC_VAR] = min(
            max((1.0 - a_r) * est[b, E_ACC_VAR] + a_r * target, fp[F_ACC_VAR_MIN]), fp[F_ACC_VAR_MAX]
        )
    est[b, E_LAST_RATIO] = ratio
    # _update_validity
    candidate = est[b, E_VAR] < fp[F_VALID_VAR] and ratio < 1.0
    if not candidate:
        est[b, E_VALID_SINCE] = _NAN
        if est[b, E_VAR] >= fp[F_VALID_VAR]:
            est[b, E_VALID] = 0.0
    elif est[b, E_VALID] == 0.0:
        if math.isnan(est[b, E_VALID_SINCE]):
            est[b, E_VALID_SINCE] = est[b, E_RUN]
        if est[b, E_RUN] - est[b, E_VALID_SINCE] >= fp[F_VALID_HYST] - 1e-12:
            est[b, E_VALID] = 1.0
            est[b, E_EVER_VALID] = 1.0
    return True


@njit(cache=True)
def _map_sent(est, sent, b, t_s, throttle, qw, qx, qy, qz):
    """ThrustMap.sent: record the throttle's upward component (ring of the newest sent.shape[1])."""
    zb_up = 1.0 - 2.0 * (qx * qx + qy * qy)
    n = int(est[b, E_SENT_N])
    cap = sent.shape[1]
    if n > 0 and t_s <= sent[b, min(n, cap) - 1, 0]:
        sent[b, min(n, cap) - 1, 1] = throttle * zb_up
        return
    if n >= cap:
        for i in range(cap - 1):
            sent[b, i, 0] = sent[b, i + 1, 0]
            sent[b, i, 1] = sent[b, i + 1, 1]
        sent[b, cap - 1, 0] = t_s
        sent[b, cap - 1, 1] = throttle * zb_up
    else:
        sent[b, n, 0] = t_s
        sent[b, n, 1] = throttle * zb_up
    est[b, E_SENT_N] = n + 1


@njit(cache=True)
def _map_measure(fp, ip, est, win, sent, wbuf, b, t_s, p_up, vx, vy, vz):
    """ThrustMap.measure with the estimator on."""
    if p_up < fp[F_MIN_HEIGHT]:
        est[b, E_WIN_N] = 0.0
        est[b, E_LAST_MEAS_T] = _NAN
        return
    w = ip[b, I_MAP_WINDOW]
    n = int(est[b, E_WIN_N])
    if n > 0 and t_s <= win[b, n - 1, 0]:
        return
    if n >= w:
        for i in range(w - 1):
            win[b, i, 0] = win[b, i + 1, 0]
            win[b, i, 1] = win[b, i + 1, 1]
        win[b, w - 1, 0] = t_s
        win[b, w - 1, 1] = vz
    else:
        win[b, n, 0] = t_s
        win[b, n, 1] = vz
        n += 1
        est[b, E_WIN_N] = n
    if n < w:
        return
    ns = min(int(est[b, E_SENT_N]), sent.shape[1])
    if ns == 0 or sent[b, 0, 0] > win[b, 0, 0]:
        return
    # the slope of the LS line through (t_i, v_i), and the throttle averaged with the same interval weights
    tm = 0.0
    vm = 0.0
    for i in range(w):
        tm += win[b, i, 0]
        vm += win[b, i, 1]
    tm /= w
    vm /= w
    dd = 0.0
    dv = 0.0
    for i in range(w):
        di = win[b, i, 0] - tm
        dd += di * di
        dv += di * (win[b, i, 1] - vm)
    acc_up = dv / dd
    tail = 0.0
    for j in range(w - 1, 0, -1):  # w_j = (t_j - t_{j-1}) sum_{i >= j} c_i, c_i = (t_i - tbar) / sum (t_k - tbar)^2
        tail += (win[b, j, 0] - tm) / dd
        wbuf[j] = tail * (win[b, j, 0] - win[b, j - 1, 0])
    thrust_up = 0.0
    for j in range(1, w):
        mid = 0.5 * (win[b, j, 0] + win[b, j - 1, 0])
        idx = 0
        for i in range(ns - 1, -1, -1):
            if sent[b, i, 0] <= mid:
                idx = i
                break
        thrust_up += wbuf[j] * sent[b, idx, 1]
    last = est[b, E_LAST_MEAS_T]
    dt = t_s - last if not math.isnan(last) else 1.0 / 200.0
    est[b, E_LAST_MEAS_T] = t_s
    v_xy = math.hypot(vx, vy)
    ran = _est_update(fp, est, b, dt, thrust_up, acc_up, v_xy, vz)
    if ran:
        est[b, E_MEAS] += 1.0
        if math.isnan(est[b, E_FIRST_MEAS_T]):
            est[b, E_FIRST_MEAS_T] = t_s
        if math.isnan(est[b, E_TTV]) and _est_status(fp, est, b) == 2:
            est[b, E_TTV] = t_s - est[b, E_FIRST_MEAS_T]


# ---------------------------------------------------------------------------------------- sensors
@njit(cache=True)
def _sensor_sample(fp, ip, sens, smp, noise, b, t, x):
    """PoseSensor.sample: one noisy sample of the true state of flight b (ring of KEEP)."""
    r = int(sens[b, S_NOISE_I])
    sens[b, S_NOISE_I] = r + 1
    pn, an, vn = fp[F_POSE_NOISE], fp[F_ATT_NOISE], fp[F_VEL_NOISE]
    keep = ip[b, I_KEEP]
    n = int(sens[b, S_N])
    if n >= keep:
        for i in range(keep - 1):
            for c in range(11):
                smp[b, i, c] = smp[b, i + 1, c]
        slot = keep - 1
    else:
        slot = n
        sens[b, S_N] = n + 1
    smp[b, slot, 0] = t
    for i in range(3):
        smp[b, slot, 1 + i] = x[b, i] + pn * noise[b, r, i]
        smp[b, slot, 4 + i] = x[b, 3 + i] + vn * noise[b, r, 6 + i]
    aw, ax, ay, az = x[b, 6], x[b, 7], x[b, 8], x[b, 9]
    if an > 0:
        rx, ry, rz = an * noise[b, r, 3], an * noise[b, r, 4], an * noise[b, r, 5]
        angle = math.sqrt(rx * rx + ry * ry + rz * rz)
        if not angle < 1e-15:
            c, k = math.cos(0.5 * angle), math.sin(0.5 * angle) / angle
            bx, by, bz = rx * k, ry * k, rz * k
            aw, ax, ay, az = (
                aw * c - ax * bx - ay * by - az * bz,
                aw * bx + ax * c + ay * bz - az * by,
                aw * by - ax * bz + ay * c + az * bx,
                aw * bz + ax * by - ay * bx + az * c,
            )
    smp[b, slot, 7], smp[b, slot, 8], smp[b, slot, 9], smp[b, slot, 10] = aw, ax, ay, az


@njit(cache=True)
def _sg_update(ip, sens, sg, b, t_s, px, py, pz):
    """SavitzkyGolayVelocity.update; the velocity into sens[b, S_VX:S_VX+3]."""
    w = ip[b, I_SG_WINDOW]
    n = int(sens[b, S_SG_N])
    if n > 0 and t_s <= sg[b, n - 1, 0]:
        slot = n - 1
    elif n >= w:
        for i in range(w - 1):
            for c in range(4):
                sg[b, i, c] = sg[b, i + 1, c]
        slot = w - 1
    else:
        slot = n
        n += 1
        sens[b, S_SG_N] = n
    sg[b, slot, 0], sg[b, slot, 1], sg[b, slot, 2], sg[b, slot, 3] = t_s, px, py, pz
    if n <= 1:
        d = 0
    elif n >= w:
        d = ip[b, I_SG_POLY]
    else:
        d = 1
    if d == 0:
        sens[b, S_VX], sens[b, S_VX + 1], sens[b, S_VX + 2] = 0.0, 0.0, 0.0
        return
    tt = sg[b, :n, 0] - sg[b, n - 1, 0]
    scale = max(-tt[0], 1e-9)
    vander = np.empty((n, d + 1))
    for i in range(n):
        s = tt[i] / scale
        v = 1.0
        for j in range(d + 1):
            vander[i, j] = v
            v = v * s
    pts = np.ascontiguousarray(sg[b, :n, 1:4])
    coef = np.linalg.lstsq(vander, pts)[0]
    sens[b, S_VX], sens[b, S_VX + 1], sens[b, S_VX + 2] = coef[1, 0] / scale, coef[1, 1] / scale, coef[1, 2] / scale


@njit(cache=True)
def _sensor_measure(fp, ip, sens, smp, sg, b, t, meas):
    """PoseSensor.measure: (p, v, q) into meas (10,)."""
    cutoff = t - fp[F_LATENCY] + 1e-9
    n = int(sens[b, S_N])
    last = -1
    for i in range(n):
        if smp[b, i, 0] <= cutoff:
            last = i
    n_usable = last + 1
    if n_usable == 0:
        n_usable = 1
        last = 0
    for i in range(3):
        meas[i] = smp[b, last, 1 + i]
        meas[3 + i] = smp[b, last, 4 + i]
    for i in range(4):
        meas[6 + i] = smp[b, last, 7 + i]
    if fp[F_VFP] != 0.0:
        for i in range(n_usable):
            stamp = smp[b, i, 0]
            if math.isnan(sens[b, S_T_FED]) or stamp > sens[b, S_T_FED]:
                _sg_update(ip, sens, sg, b, stamp, smp[b, i, 1], smp[b, i, 2], smp[b, i, 3])
                sens[b, S_T_FED] = stamp
        for i in range(3):
            meas[3 + i] = sens[b, S_VX + i]


@njit(cache=True)
def _step_to(x, pt, sens, b, t_target, g, fp, drag, gust, ngust, nd, osc, no, gbuf, gsc):
    """plant_step_to: advance flight b to t_target holding its last command (nothing before the first)."""
    h = t_target - pt[b]
    if sens[b, S_HAS_CMD] == 0.0 or h <= 1e-12:
        return
    _plant_step(
        x, pt, b, sens[b, S_CMD], sens[b, S_CMD + 1], sens[b, S_CMD + 2], sens[b, S_CMD + 3], h, g, fp, drag,
        gust, ngust, nd, osc, no, gbuf, gsc,
    )  # fmt: skip


# ---------------------------------------------------------------------------------------- baselines
@njit(cache=True)
def _rot(qw, qx, qy, qz, r):
    """quat_to_rot into r (3, 3)."""
    r[0, 0] = qw * qw + qx * qx - qy * qy - qz * qz
    r[0, 1] = 2 * (qx * qy - qw * qz)
    r[0, 2] = 2 * (qx * qz + qw * qy)
    r[1, 0] = 2 * (qx * qy + qw * qz)
    r[1, 1] = qw * qw - qx * qx + qy * qy - qz * qz
    r[1, 2] = 2 * (qy * qz - qw * qx)
    r[2, 0] = 2 * (qx * qz - qw * qy)
    r[2, 1] = 2 * (qy * qz + qw * qx)
    r[2, 2] = qw * qw - qx * qx - qy * qy + qz * qz


@njit(cache=True)
def _attitude_from_force(f, yaw, rd):
    """baselines.attitude_from_force: R_des (3, 3) into rd, z_B along f (3,), heading yaw (rad)."""
    n = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    if n > 1e-9:
        z0, z1, z2 = f[0] / n, f[1] / n, f[2] / n
    else:
        z0, z1, z2 = 0.0, 0.0, 1.0
    c0, c1 = -math.sin(yaw), math.cos(yaw)  # y_c = [-sin, cos, 0]
    x0 = c1 * z2
    x1 = -c0 * z2
    x2 = c0 * z1 - c1 * z0
    nx = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if nx > 1e-9:
        x0, x1, x2 = x0 / nx, x1 / nx, x2 / nx
    else:
        x0, x1, x2 = math.cos(yaw), math.sin(yaw), 0.0
    y0 = z1 * x2 - z2 * x1
    y1 = z2 * x0 - z0 * x2
    y2 = z0 * x1 - z1 * x0
    rd[0, 0], rd[1, 0], rd[2, 0] = x0, x1, x2
    rd[0, 1], rd[1, 1], rd[2, 1] = y0, y1, y2
    rd[0, 2], rd[1, 2], rd[2, 2] = z0, z1, z2


@njit(cache=True)
def _rot_to_quat(r):
    """quat.rot_to_quat (Shepperd, w >= 0, normalised) of r (3, 3): (w, x, y, z)."""
    t0 = r[0, 0] + r[1, 1] + r[2, 2]
    t1 = r[0, 0] - r[1, 1] - r[2, 2]
    t2 = -r[0, 0] + r[1, 1] - r[2, 2]
    t3 = -r[0, 0] - r[1, 1] + r[2, 2]
    k, tk = 0, t0
    if t1 > tk:
        k, tk = 1, t1
    if t2 > tk:
        k, tk = 2, t2
    if t3 > tk:
        k, tk = 3, t3
    s = math.sqrt(1.0 + tk) * 2.0
    if k == 0:
        w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    elif k == 1:
        w, x, y, z = (r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    elif k == 2:
        w, x, y, z = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s
    else:
        w, x, y, z = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


#: gains layout (shared by the batch): geometric kp (3), kv (3), kr (3); cascade pos_p, vel_p, vel_i, vel_d,
#: att_p (3 each), max_vel_m_s, max_int_m_s2
N_GAINS = 17


@njit(cache=True)
def _baseline(ctrl_kind, gains, ctrl, b, t, meas, xn, un, r, rd, f):
    """GeometricController.command or CascadeController.command for flight b: (tau, wx, wy, wz)."""
    qw, qx, qy, qz = xn[6], xn[7], xn[8], xn[9]
    zq0 = 2 * (qw * qy + qx * qz)
    zq1 = 2 * (qy * qz - qw * qx)
    zq2 = qw * qw - qx * qx - qy * qy + qz * qz
    yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    if ctrl_kind == CTRL_GEOMETRIC:
        f[0] = un[0] * zq0 + gains[0] * (xn[0] - meas[0]) + gains[3] * (xn[3] - meas[3])
        f[1] = un[0] * zq1 + gains[1] * (xn[1] - meas[1]) + gains[4] * (xn[4] - meas[4])
        f[2] = un[0] * zq2 + gains[2] * (xn[2] - meas[2]) + gains[5] * (xn[5] - meas[5])
    else:
        v0 = xn[3] + gains[0] * (xn[0] - meas[0])
        v1 = xn[4] + gains[1] * (xn[1] - meas[1])
        v2 = xn[5] + gains[2] * (xn[2] - meas[2])
        speed = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if speed > gains[15]:
            sc = gains[15] / speed
            v0, v1, v2 = v0 * sc, v1 * sc, v2 * sc
        ev0, ev1, ev2 = v0 - meas[3], v1 - meas[4], v2 - meas[5]
        dv0 = dv1 = dv2 = 0.0
        if ctrl[b, C_HAS_LAST] != 0.0 and t > ctrl[b, C_LAST_T]:
            h = t - ctrl[b, C_LAST_T]
            lim = gains[16]
            ctrl[b, C_INT] = min(max(ctrl[b, C_INT] + gains[6] * ev0 * h, -lim), lim)
            ctrl[b, C_INT + 1] = min(max(ctrl[b, C_INT + 1] + gains[7] * ev1 * h, -lim), lim)
            ctrl[b, C_INT + 2] = min(max(ctrl[b, C_INT + 2] + gains[8] * ev2 * h, -lim), lim)
            dv0 = (meas[3] - ctrl[b, C_LAST_V]) / h
            dv1 = (meas[4] - ctrl[b, C_LAST_V + 1]) / h
            dv2 = (meas[5] - ctrl[b, C_LAST_V + 2]) / h
        ctrl[b, C_LAST_T] = t
        ctrl[b, C_HAS_LAST] = 1.0
        ctrl[b, C_LAST_V], ctrl[b, C_LAST_V + 1], ctrl[b, C_LAST_V + 2] = meas[3], meas[4], meas[5]
        f[0] = un[0] * zq0 + gains[3] * ev0 + ctrl[b, C_INT] - gains[9] * dv0
        f[1] = un[0] * zq1 + gains[4] * ev1 + ctrl[b, C_INT + 1] - gains[10] * dv1
        f[2] = un[0] * zq2 + gains[5] * ev2 + ctrl[b, C_INT + 2] - gains[11] * dv2
    _rot(meas[6], meas[7], meas[8], meas[9], r)
    tau = f[0] * r[0, 2] + f[1] * r[1, 2] + f[2] * r[2, 2]
    _attitude_from_force(f, yaw, rd)
    m = r.T @ rd  # R^T R_d
    ff0 = m[0, 0] * un[1] + m[0, 1] * un[2] + m[0, 2] * un[3]
    ff1 = m[1, 0] * un[1] + m[1, 1] * un[2] + m[1, 2] * un[3]
    ff2 = m[2, 0] * un[1] + m[2, 1] * un[2] + m[2, 2] * un[3]
    if ctrl_kind == CTRL_GEOMETRIC:
        e = rd.T @ r - m  # R_d^T R - R^T R_d
        er0 = 0.5 * (e[2, 1] - e[1, 2])
        er1 = 0.5 * (e[0, 2] - e[2, 0])
        er2 = 0.5 * (e[1, 0] - e[0, 1])
        return tau, ff0 - gains[6] * er0, ff1 - gains[7] * er1, ff2 - gains[8] * er2
    dw, dx, dy, dz = _rot_to_quat(rd)
    # q_e = conj(q) (x) q_d
    aw, ax, ay, az = meas[6], -meas[7], -meas[8], -meas[9]
    ew = aw * dw - ax * dx - ay * dy - az * dz
    ex = aw * dx + ax * dw + ay * dz - az * dy
    ey = aw * dy - ax * dz + ay * dw + az * dx
    ez = aw * dz + ax * dy - ay * dx + az * dw
    sg = math.copysign(1.0, ew)
    return (
        tau,
        2.0 * gains[12] * sg * ex + ff0,
        2.0 * gains[13] * sg * ey + ff1,
        2.0 * gains[14] * sg * ez + ff2,
    )


# ------------------------------------------------------------------------------ the disturbance observer
@njit(cache=True)
def _observe(fp, c, t, vx, vy, vz, height):
    """DisturbanceObserver.observe for one flight: c its ctrl row, fp its parameters; the measured velocity
    (m/s, world z up) and height (m) at t. The same operations in the same order."""
    skip = c[C_OB_SKIP] != 0.0
    c[C_OB_SKIP] = 0.0
    if not height >= fp[F_OBS_MIN_H]:
        skip = True
    finite = math.isfinite(vx) and math.isfinite(vy) and math.isfinite(vz)
    if c[C_OB_HAS_LAST] == 0.0 or skip or c[C_OB_HAS_VH] == 0.0 or not finite:
        if finite:
            c[C_OB_VH], c[C_OB_VH + 1], c[C_OB_VH + 2] = vx, vy, vz
            c[C_OB_HAS_VH] = 1.0
        else:
            c[C_OB_HAS_VH] = 0.0
        return
    dt = t - c[C_OB_T]
    if not (0.0 < dt <= fp[F_OBS_MAX_STEP]):
        c[C_OB_VH], c[C_OB_VH + 1], c[C_OB_VH + 2] = vx, vy, vz
        return
    w = fp[F_OBS_W]
    tau = c[C_OB_TAU]
    qw, qx, qy, qz = c[C_OB_Q], c[C_OB_Q + 1], c[C_OB_Q + 2], c[C_OB_Q + 3]
    # a_model = tau z_B(q) - g z_W (quat.z_body)
    ax = tau * (2 * (qw * qy + qx * qz)) - 0.0
    ay = tau * (2 * (qy * qz - qw * qx)) - 0.0
    az = tau * (qw * qw - qx * qx - qy * qy + qz * qz) - fp[F_OBS_G]
    c1 = 3.0 * w * dt
    c2 = 3.0 * w * w * dt
    c3 = fp[F_OBS_W3] * dt
    lim = fp[F_OBS_LIM]
    v = (vx, vy, vz)
    a = (ax, ay, az)
    for i in range(3):
        d = c[C_OB_D + i]
        dd = c[C_OB_DD + i]
        v_pred = c[C_OB_VH + i] + dt * (a[i] + d)
        d_pred = d + dt * dd
        r = v[i] - v_pred
        c[C_OB_VH + i] = v_pred + c1 * r
        d = d_pred + c2 * r
        if d < -lim:
            d = -lim
        elif d > lim:
            d = lim
        dd = dd + c3 * r
        if abs(d) >= lim and ((dd > 0.0 and d > 0.0) or (dd < 0.0 and d < 0.0)):
            dd = 0.0  # anti-windup: no rate pushing further out
        c[C_OB_D + i] = d
        c[C_OB_DD + i] = dd
    c[C_OB_UPDATES] += 1.0


@njit(cache=True)
def _shifted_nominal(xn, un, c, xo, uo):
    """core.disturbance_observer.shifted_nominal: X* (10), U* (4) shifted by d_hat, d_dot_hat of the ctrl row c
    into xo, uo (the thrust vector f* - d_hat; the rates' d_dot term)."""
    for i in range(10):
        xo[i] = xn[i]
    for i in range(4):
        uo[i] = un[i]
    qw, qx, qy, qz = xn[6], xn[7], xn[8], xn[9]
    z0x = 2 * (qw * qy + qx * qz)
    z0y = 2 * (qy * qz - qw * qx)
    z0z = qw * qw - qx * qx - qy * qy + qz * qz
    fx = un[0] * z0x - c[C_OB_D]
    fy = un[0] * z0y - c[C_OB_D + 1]
    fz = un[0] * z0z - c[C_OB_D + 2]
    tau = math.sqrt(fx * fx + fy * fy + fz * fz)
    if tau <= 0.0 or not math.isfinite(tau):
        return
    z1x, z1y, z1z = fx / tau, fy / tau, fz / tau
    ax = z0y * z1z - z0z * z1y  # np.cross(z0, z1)
    ay = z0z * z1x - z0x * z1z
    az = z0x * z1y - z0y * z1x
    s = math.sqrt(ax * ax + ay * ay + az * az)
    if s > 1e-15:
        half = 0.5 * math.atan2(s, z0x * z1x + z0y * z1y + z0z * z1z)
        sh = math.sin(half)
        rw, rx, ry, rz = math.cos(half), sh * ax / s, sh * ay / s, sh * az / s
        xo[6] = rw * qw - rx * qx - ry * qy - rz * qz  # quat_mul(q_rot, q0)
        xo[7] = rw * qx + rx * qw + ry * qz - rz * qy
        xo[8] = rw * qy - rx * qz + ry * qw + rz * qx
        xo[9] = rw * qz + rx * qy - ry * qx + rz * qw
    uo[0] = tau
    ddx, ddy, ddz = c[C_OB_DD], c[C_OB_DD + 1], c[C_OB_DD + 2]
    if ddx != 0.0 or ddy != 0.0 or ddz != 0.0:
        w, x, y, z = xo[6], xo[7], xo[8], xo[9]
        r00 = w * w + x * x - y * y - z * z  # quat_to_rot: columns x_B, y_B
        r10 = 2 * (x * y + w * z)
        r20 = 2 * (x * z - w * y)
        r01 = 2 * (x * y - w * z)
        r11 = w * w - x * x + y * y - z * z
        r21 = 2 * (y * z + w * x)
        uo[1] += (r01 * ddx + r11 * ddy + r21 * ddz) / tau
        uo[2] -= (r00 * ddx + r10 * ddy + r20 * ddz) / tau


# ---------------------------------------------------------------------------------------- the loop
@njit(cache=True)
def _nominal(t, sched_t0, sched_dt, k_s, x_s, u_s, w_s, horizon, has_hold, hold_k, hold_x, hold_u, kt, xn, un, wn):
    """GameController.nominal (+ omega*): K (4, n), X* (10), U* (4), omega* (3) at t into kt, xn, un, wn.

    Returns whether the hold is in force."""
    held = has_hold and t > horizon
    if held:
        kt[:, :] = hold_k
        xn[:] = hold_x
        un[:] = hold_u
        wn[:] = 0.0
        return True
    xx = (t - sched_t0) / sched_dt
    n1 = k_s.shape[0] - 1
    if not xx > 0.0:
        i, w = 0, 0.0
    elif xx >= n1:
        i, w = n1 - 1, 1.0
    else:
        i = int(xx)
        w = xx - i
    kt[:, :] = k_s[i] + w * (k_s[i + 1] - k_s[i])
    xn[:] = x_s[i] + w * (x_s[i + 1] - x_s[i])
    qn = math.sqrt(xn[6] * xn[6] + xn[7] * xn[7] + xn[8] * xn[8] + xn[9] * xn[9])
    for j in range(6, 10):
        xn[j] = xn[j] / qn
    un[:] = u_s[i] + w * (u_s[i + 1] - u_s[i])
    wn[:] = w_s[i] + w * (w_s[i + 1] - w_s[i])
    return False


@njit(cache=True)
def run_ticks(
    k0,
    k1,
    ctrl_kind,
    gains,
    integral,
    rate_lag,
    integral_limit,
    integral_engage,
    ctrl_dt,
    rate_dt,
    g,
    sched_t0,
    sched_dt,
    k_s,
    x_s,
    u_s,
    w_s,
    horizon,
    has_hold,
    hold_k,
    hold_x,
    hold_u,
    fp,
    ip,
    drag,
    gust,
    ngust,
    osc,
    noise,
    x,
    pt,
    ctrl,
    est,
    win,
    sent,
    sens,
    smp,
    sg,
    xs,
    us,
    sat,
    thr,
    status,
    om,
    abort,
):
    """Fly ticks k0 <= k < k1 of every flight (module docstring); the states are updated in place.

    Shared: the schedule (k_s (Ns, 4, n), x_s (Ns, 10), u_s (Ns, 4), w_s (Ns, 3) omega*), the hold
    (hold_k (4, n), hold_x (10), hold_u (4)). Per flight b: fp (B, N_F), ip (B, N_I) parameters,
    drag (B, ND, 6) [D, w0], gust (B, ND, 3, K, 3) [amp, omega, phase], ngust (B, ND), osc (B, NO, 5)
    [A, omega, phase], noise (B, R, 9); states x (B, 14) (plant: p, v, q, omega_a, tau_a), pt (B,) plant
    time, ctrl (B, N_CTRL), est (B, N_EST), win (B, W, 2), sent (B, S, 2), sens (B, N_SENS),
    smp (B, KEEP, 11), sg (B, SGW, 4); outputs on the ticks: xs (B, N+1, 10), us (B, N+1, 4), sat
    (B, N+1, 5), thr (B, N+1, 3) [throttle, h used, h true], status (B, N+1), om (B, N+1, 3) the plant's
    actual body rates (rad/s, body FLU, after lag and bias: what a gyro measures) and abort (B,) (the tick
    of a non-finite command, or -1).
    """
    nb = fp.shape[0]
    n_state = k_s.shape[2]
    kt = np.empty((4, n_state))
    xn = np.empty(10)
    un = np.empty(4)
    wn = np.empty(3)
    xo = np.empty(10)  # the nominal shifted by a flight's disturbance estimate
    uo = np.empty(4)
    wo = np.empty(3)
    ea = np.empty(n_state)
    meas = np.empty(10)
    flags = np.zeros(5, dtype=np.bool_)
    rmat = np.empty((3, 3))
    gbuf = np.zeros((3, drag.shape[1], 3))
    gsc = np.zeros((4, gust.shape[1], 3, gust.shape[3]))
    wbuf = np.zeros(win.shape[1])
    rdes = np.empty((3, 3))
    fvec = np.empty(3)
    for k in range(k0, k1):
        tk = k * rate_dt
        _nominal(tk, sched_t0, sched_dt, k_s, x_s, u_s, w_s, horizon, has_hold, hold_k, hold_x, hold_u, kt, xn, un, wn)
        for b in range(nb):
            n = ip[b, I_N_TICKS]
            if k > n or abort[b] >= 0:
                continue
            nd = ip[b, I_N_DRAG]
            no = ip[b, I_N_OSC]
            fpb = fp[b]
            sensors = fpb[F_SENS_ON] != 0.0
            # 1. the measurement
            if not sensors:
                for i in range(10):
                    meas[i] = x[b, i]
            else:
                period = fpb[F_PERIOD]
                while sens[b, S_J] * period <= tk + 1e-12:
                    tj = sens[b, S_J] * period
                    _step_to(x, pt, sens, b, tj, g, fpb, drag[b], gust[b], ngust[b], nd, osc[b], no, gbuf, gsc)
                    _sensor_sample(fpb, ip, sens, smp, noise, b, tj, x)
                    sens[b, S_J] += 1.0
                _step_to(x, pt, sens, b, tk, g, fpb, drag[b], gust[b], ngust[b], nd, osc[b], no, gbuf, gsc)
                _sensor_measure(fpb, ip, sens, smp, sg, b, tk, meas)
            for i in range(10):
                xs[b, k, i] = x[b, i]
            om[b, k, 0] = x[b, 10] + fpb[F_BX]  # Plant.omega_body: what a gyro measures
            om[b, k, 1] = x[b, 11] + fpb[F_BY]
            om[b, k, 2] = x[b, 12] + fpb[F_BZ]
            path_on = fpb[F_PATH_ON] != 0.0
            est_on = fpb[F_EST_ON] != 0.0
            if path_on and est_on:
                _map_measure(fpb, ip, est, win, sent, wbuf, b, tk, meas[2], meas[3], meas[4], meas[5])
            # 2. the command
            if ctrl_kind == CTRL_GAME:
                obs_on = fpb[F_OBS_ON] != 0.0
                if obs_on:  # GameController.command: observe, then the nominal shifted by the estimate
                    _observe(fpb, ctrl[b], tk, meas[3], meas[4], meas[5], meas[2])
                    _shifted_nominal(xn, un, ctrl[b], xo, uo)
                    for i in range(3):  # the shift's rates (its d_dot term) are the actual rates' too
                        wo[i] = wn[i] + (uo[i + 1] - un[i + 1])
                    xe, ue, we = xo, uo, wo
                else:
                    xe, ue, we = xn, un, wn
                for i in range(6):
                    ea[i] = meas[i] - xe[i]
                qdot = meas[6] * xe[6] + meas[7] * xe[7] + meas[8] * xe[8] + meas[9] * xe[9]
                sgn = -1.0 if qdot < 0.0 else 1.0
                for i in range(6, 10):
                    ea[i] = sgn * meas[i] - xe[i]
                j = 10
                if integral:
                    for i in range(3):
                        ea[j + i] = ctrl[b, C_XI + i]
                    j += 3
                if rate_lag:
                    ea[j] = om[b, k, 0] - we[0]
                    ea[j + 1] = om[b, k, 1] - we[1]
                    ea[j + 2] = om[b, k, 2] - we[2]
                u0 = ue[0]
                u1 = ue[1]
                u2 = ue[2]
                u3 = ue[3]
                for i in range(n_state):
                    u0 -= kt[0, i] * ea[i]
                    u1 -= kt[1, i] * ea[i]
                    u2 -= kt[2, i] * ea[i]
                    u3 -= kt[3, i] * ea[i]
                ctrl[b, C_HAS_XIB] = 0.0
                # integral separation: no integration while ||e_p|| > integral_engage (inf: always)
                if integral and math.sqrt(ea[0] * ea[0] + ea[1] * ea[1] + ea[2] * ea[2]) <= integral_engage:
                    for i in range(3):
                        ctrl[b, C_XIB + i] = ctrl[b, C_XI + i]
                        ctrl[b, C_XI + i] = min(
                            max(ctrl[b, C_XI + i] + ctrl_dt * ea[i], -integral_limit), integral_limit
                        )
                    ctrl[b, C_HAS_XIB] = 1.0
                elif integral:
                    ctrl[b, C_SEPARATED] += 1.0
                if obs_on:  # DisturbanceObserver.sent: the command's tau and the attitude measured
                    ctrl[b, C_OB_T] = tk
                    ctrl[b, C_OB_TAU] = u0
                    for i in range(4):
                        ctrl[b, C_OB_Q + i] = meas[6 + i]
                    ctrl[b, C_OB_HAS_LAST] = 1.0
            else:
                u0, u1, u2, u3 = _baseline(ctrl_kind, gains, ctrl, b, tk, meas, xn, un, rmat, rdes, fvec)
            us[b, k, 0] = u0
            us[b, k, 1] = u1
            us[b, k, 2] = u2
            us[b, k, 3] = u3
            if not math.isfinite(u0 + u1 + u2 + u3):
                abort[b] = k
                continue
            # 3. the throttle path and the plant's clip
            if path_on:
                h_used = est[b, E_TH] if est_on else fpb[F_MAP_SEED]
                raw = h_used * u0 / fpb[F_MAP_G]
                th = min(max(raw, fpb[F_THR_MIN]), fpb[F_THR_MAX])
                if est_on:
                    _map_sent(est, sent, b, tk, th, meas[6], meas[7], meas[8], meas[9])
                h_true = min(fpb[F_HOVER0] + fpb[F_SAG] * max(tk, 0.0), 1.0)
                thr[b, k, 0] = th
                thr[b, k, 1] = h_used
                thr[b, k, 2] = h_true
                status[b, k] = _est_status(fpb, est, b) if est_on else 0
                tau_cmd = th * g / h_true
                tc, wxc, wyc, wzc = _clip(fpb, tau_cmd, u1, u2, u3, flags)
                sat[b, k, 0] = raw < fpb[F_THR_MIN]
                sat[b, k, 1] = raw > fpb[F_THR_MAX]
                for i in range(2, 5):
                    sat[b, k, i] = flags[i]
            else:
                tc, wxc, wyc, wzc = _clip(fpb, u0, u1, u2, u3, flags)
                for i in range(5):
                    sat[b, k, i] = flags[i]
            # note_clipped (the integral's anti-windup)
            if ctrl_kind == CTRL_GAME:
                clipped = False
                for i in range(5):
                    clipped = clipped or sat[b, k, i]
                if clipped and fpb[F_OBS_ON] != 0.0:
                    ctrl[b, C_OB_SKIP] = 1.0  # DisturbanceObserver.skip: the interval is not integrated
                if clipped and ctrl[b, C_HAS_XIB] != 0.0:
                    for i in range(3):
                        ctrl[b, C_XI + i] = ctrl[b, C_XIB + i]
                    ctrl[b, C_FROZEN] += 1.0
                ctrl[b, C_HAS_XIB] = 0.0
            # 4. the plant
            if k < n:
                if not sensors:
                    _plant_step(
                        x,
                        pt,
                        b,
                        tc,
                        wxc,
                        wyc,
                        wzc,
                        rate_dt,
                        g,
                        fpb,
                        drag[b],
                        gust[b],
                        ngust[b],
                        nd,
                        osc[b],
                        no,
                        gbuf,
                        gsc,
                    )
                sens[b, S_HAS_CMD] = 1.0
                sens[b, S_CMD], sens[b, S_CMD + 1], sens[b, S_CMD + 2], sens[b, S_CMD + 3] = tc, wxc, wyc, wzc


def compiled_in_cache() -> bool:
    """Whether this environment holds the compiled kernel already (numba's cache index of :func:`run_ticks`);
    True when that cannot be told (the caller then says nothing)."""
    try:
        return os.path.exists(run_ticks._cache._cache_file._index_path)
    except Exception:  # numba's cache internals moved: no notice rather than a wrong one
        return True


def warm_up() -> None:
    """Compile (first time in an environment) or load from the cache the kernel, flying no tick.

    The argument types are those :mod:`gameflight.sim.batch` passes, so no later call compiles again.
    """
    f3 = np.zeros((1, 1, 1))
    run_ticks(
        0, 0, CTRL_GAME, np.zeros(N_GAINS), False, False, 0.0, math.inf, 0.01, 0.005, 9.81, 0.0, 0.01,
        np.zeros((2, 4, 10)), np.zeros((2, 10)), np.zeros((2, 4)), np.zeros((2, 3)), 0.01, False,
        np.zeros((4, 10)), np.zeros(10), np.zeros(4), np.zeros((1, N_F)), np.zeros((1, N_I), dtype=np.int64),
        f3, np.zeros((1, 1, 3, 1, 3)), np.zeros((1, 1), dtype=np.int64), f3, f3, np.zeros((1, 14)), np.zeros(1),
        np.zeros((1, N_CTRL)), np.zeros((1, N_EST)), f3, f3, np.zeros((1, N_SENS)), f3, f3, f3, f3,
        np.zeros((1, 1, 5), dtype=np.bool_), f3, np.zeros((1, 1), dtype=np.int8), f3, np.full(1, -1, dtype=np.int64),
    )  # fmt: skip
