"""The multicopter's right-hand side, eq. (1), with disturbance terms: written once.

In the paper's frames (world z up, body z along the thrust; :mod:`gameflight.core.state`)::

    p' = v                                                       (1a)
    v' = -g z_W + (tau + tau_D) z_B(q) + a_D(t, v, q)            (1b)
    q' = 1/2 [Q^T; W](q) (omega + omega_D)                       (1c)

The disturbance ("nature", the second player of the game) is a set of
:class:`Term` objects (one module per kind in :mod:`gameflight.core.terms`);
each contributes to one or more of: the specific force ``a_D`` (world,
m/s^2, a function of t, v and q), the thrust ``tau_D`` (m/s^2 along body z,
constant) and the body rate ``omega_D`` (rad/s, body FLU,
constant). :class:`Dynamics` sums them into the one right-hand side the SITL
plant integrates (:meth:`Dynamics.rhs`, unrolled on Python floats: for a
10-state system this is several times faster than small numpy arrays); every
term also gives its vectorised numpy form (:meth:`Term.acceleration`), the
independent reference the tests integrate.

A new term is one :class:`Term` subclass in a new module of
:mod:`gameflight.core.terms`; the plant and the flights do not change.

The compiled engine (:mod:`gameflight.sim.kernel`, B flights stepped together) cannot call Python per
substep, so it knows a fixed family of accelerations, and a term reaches it by declaring its
coefficients in that family (:meth:`Term.acceleration_forms`):

- :class:`DragForm`: ``-R(q) D R(q)^T (v - w0 - sum_k amp_k sin(omega_k t + phi_k))`` per world axis
  (drag on the air velocity, a constant wind and gust sinusoids);
- :class:`ForceForm`: a constant world-frame ``a_D``;
- :class:`OscillationForm`: ``A sin(omega t + phi)``, world frame;

and the thrust and rate biases (:attr:`Term.thrust_m_s2`, :attr:`Term.rate_rad_s`) of every term. A term
whose acceleration is none of these returns None (the default for any term with an
:meth:`~Term.acceleration_fn`): a flight with such a term is flown by the per-flight Python path
(:func:`gameflight.sim.reference.simulate_reference`), and its meta says so (``engine``). The module of a
new term may declare its forms, or not: it is still one module. If it
declares its mission ``key`` and its parameters as marked dataclass fields
(:mod:`gameflight.core.parameters`), defining it registers it in
:data:`TERM_KINDS` and :mod:`gameflight.config.disturbance` derives its key of
the ``sitl.disturbance`` section from it: the module plus its test is all. A
term whose mission form needs more than its fields (a rate bias given as a
fraction of the nominal's peak, gusts drawn from the run's Generator, a wind
that acts through the drag) has a hand-written spec there.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar, Optional

import numpy as np

from gameflight.core.parameters import check_parameters, parameters

__all__ = [
    "AccelerationFn",
    "Term",
    "TERM_KINDS",
    "Disturbance",
    "Dynamics",
    "DragForm",
    "ForceForm",
    "OscillationForm",
    "AccelerationForm",
    "forms_acceleration",
    "rhs_base",
    "drag_acceleration",
    "oscillation_acceleration",
    "forms_rhs",
    "gusts_start",
    "gusts_advance",
    "rk4_substeps",
    "rk4_substeps_with",
    "PackedForms",
    "pack_forms",
    "plant_record",
    "N_PP",
]

#: a term's acceleration in float form: a(t, vx, vy, vz, qw, qx, qy, qz) -> (ax, ay, az), world, m/s^2
AccelerationFn = Callable[[float, float, float, float, float, float, float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class DragForm:
    """Drag on the air velocity (world, m/s^2)::

        a_D = -R(q) D R(q)^T u,   u_i = v_i - w0_i - sum_k amp[i][k] sin(omega[i][k] t + phase[i][k])

    ``d_per_s`` D = diag (1/s, body axes), ``wind_m_s`` w0 (world, m/s), ``gust_modes`` per world axis a
    tuple of (amp m/s, omega rad/s, phase rad), the same number on each axis.
    """

    d_per_s: tuple[float, float, float]
    wind_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_modes: tuple[tuple[tuple[float, float, float], ...], ...] = ((), (), ())


@dataclass(frozen=True)
class ForceForm:
    """A constant a_D (world, m/s^2)."""

    per_mass_m_s2: tuple[float, float, float]


@dataclass(frozen=True)
class OscillationForm:
    """a_D = A sin(omega t + phi) (world, m/s^2; omega rad/s, phi rad)."""

    amplitude_m_s2: tuple[float, float, float]
    omega_rad_s: float
    phase_rad: float


#: the accelerations the compiled engine knows (module docstring)
AccelerationForm = DragForm | ForceForm | OscillationForm


def forms_acceleration(forms, t: float, v: np.ndarray, q: np.ndarray) -> np.ndarray:
    """a_D (3,) of a tuple of forms at one t (s), v (3,) m/s, q (4,): the family's equations in numpy
    (what the compiled kernel evaluates), to check a term's forms against its :meth:`Term.acceleration`."""
    w, x, y, z = (float(c) for c in q)
    r = np.array(
        [
            [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
        ]
    )
    total = np.zeros(3)
    for f in forms:
        if isinstance(f, DragForm):
            gust = [sum(a * np.sin(om * t + ph) for a, om, ph in axis) for axis in f.gust_modes]
            u = np.asarray(v, dtype=float) - np.asarray(f.wind_m_s) - np.asarray(gust, dtype=float)
            total += -r @ (np.asarray(f.d_per_s) * (r.T @ u))
        elif isinstance(f, ForceForm):
            total += np.asarray(f.per_mass_m_s2, dtype=float)
        elif isinstance(f, OscillationForm):
            total += np.asarray(f.amplitude_m_s2, dtype=float) * np.sin(f.omega_rad_s * t + f.phase_rad)
        else:
            raise TypeError(f"not an acceleration form: {f!r}")
    return total


#: every term class a mission can name, by its ``key`` in ``sitl.disturbance`` (filled in by Term.__init_subclass__)
TERM_KINDS: dict[str, type[Term]] = {}


class Term:
    """One disturbance term of eq. (1); by default it contributes nothing.

    A subclass overrides what it acts on: :meth:`acceleration_fn` and
    :meth:`acceleration` (the specific force a_D, world, m/s^2),
    :attr:`thrust_m_s2` (tau_D) and :attr:`rate_rad_s` (omega_D, body FLU).

    A frozen dataclass subclass with a ``key`` (ClassVar) is a mission term: its
    marked fields are its mission parameters (checked in core by
    :meth:`__post_init__`), :meth:`describe` its label in summaries.
    """

    #: tau_D, m/s^2 along body z
    thrust_m_s2: float = 0.0
    #: omega_D, rad/s, body (FLU)
    rate_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: the term's key in the mission's ``sitl.disturbance`` section (None: not a mission term, or config's own)
    key: ClassVar[Optional[str]] = None

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        key = cls.__dict__.get("key")
        if key is not None and TERM_KINDS.setdefault(key, cls) is not cls:
            raise TypeError(
                f"disturbance term {key!r} is defined twice: {TERM_KINDS[key].__qualname__}, {cls.__qualname__}"
            )

    def __post_init__(self):
        """A mission term's fields are checked against their markers (an InputError naming ``key field``)."""
        if type(self).key is not None:
            check_parameters(self, type(self).key)

    def describe(self) -> str:
        """The term's label in summaries: by default its key and its parameters with their units."""
        values = ", ".join(
            f"{p.name} {getattr(self, p.name)}" + (f" {p.unit}" if p.unit else "") for p in parameters(type(self))
        )
        return f"{type(self).key} {values}".strip()

    def acceleration_fn(self) -> Optional[AccelerationFn]:
        """The float form of a_D for the plant, or None if the term adds no acceleration."""
        return None

    def acceleration(self, t, v: np.ndarray, q: np.ndarray) -> np.ndarray:
        """a_D (world, m/s^2), vectorised: t scalar or (N,), v (3,) or (N, 3), q (4,) or (N, 4)."""
        return np.zeros(np.broadcast_shapes(np.shape(v), np.shape(q)[:-1] + (3,)))

    def acceleration_forms(self) -> Optional[tuple[AccelerationForm, ...]]:
        """a_D as coefficients of the compiled engine's family (module docstring), or None if it is not.

        By default: () for a term without acceleration, None (unknown to the engine) for any other.
        """
        return () if self.acceleration_fn() is None else None


@dataclass(frozen=True)
class Disturbance:
    """The disturbance of one flight: its terms and a readable name for each part."""

    terms: tuple[Term, ...] = ()
    #: human-readable names of the parts, for summaries
    parts: tuple[str, ...] = field(default=())

    @property
    def thrust_bias_m_s2(self) -> float:
        """Sum of the terms' tau_D, m/s^2."""
        return float(sum(term.thrust_m_s2 for term in self.terms))

    @property
    def rate_bias_rad_s(self) -> tuple[float, float, float]:
        """Sum of the terms' omega_D, rad/s, body FLU."""
        total = [0.0, 0.0, 0.0]
        for term in self.terms:
            for i in range(3):
                total[i] += float(term.rate_rad_s[i])
        return tuple(total)

    def acceleration(self, t, v, q) -> np.ndarray:
        """Sum of the terms' a_D (world, m/s^2), vectorised (see :meth:`Term.acceleration`)."""
        total = np.zeros(np.broadcast_shapes(np.shape(v), np.shape(q)[:-1] + (3,)))
        for term in self.terms:
            total = total + term.acceleration(t, v, q)
        return total

    def __add__(self, other: Disturbance) -> Disturbance:
        return Disturbance(terms=self.terms + other.terms, parts=self.parts + other.parts)

    def describe(self) -> str:
        return " + ".join(self.parts) if self.parts else "none"


class Dynamics:
    """Eq. (1) with a :class:`Disturbance`: :attr:`rhs` is the one right-hand side.

    ``rhs(t, vx, vy, vz, qw, qx, qy, qz, tau, wx, wy, wz)`` takes the actual
    thrust (m/s^2) and body rates (rad/s, body) before the disturbance and
    returns ``(ax, ay, az, qw', qx', qy', qz')``; p' = v is left to the
    integrator. Floats in, floats out.
    """

    def __init__(self, g: float, disturbance: Disturbance = Disturbance()):
        self.g = float(g)
        self.disturbance = disturbance
        self.rhs = self._make_rhs()

    def _make_rhs(self):
        g = self.g
        tb = self.disturbance.thrust_bias_m_s2
        bx, by, bz = self.disturbance.rate_bias_rad_s
        accel = tuple(fn for fn in (term.acceleration_fn() for term in self.disturbance.terms) if fn is not None)
        # the first acceleration term is called directly (the common case has one: the drag), the rest in a loop
        a_first = accel[0] if accel else None
        a_rest = accel[1:]

        def rhs(t, vx, vy, vz, qw, qx, qy, qz, tau, wx, wy, wz):
            ax, ay, az, dw, dx, dy, dz = rhs_base(tau + tb, wx + bx, wy + by, wz + bz, qw, qx, qy, qz, g)
            if a_first is not None:
                ex, ey, ez = a_first(t, vx, vy, vz, qw, qx, qy, qz)
                ax += ex
                ay += ey
                az += ez
                for a_term in a_rest:
                    ex, ey, ez = a_term(t, vx, vy, vz, qw, qx, qy, qz)
                    ax += ex
                    ay += ey
                    az += ez
            return ax, ay, az, dw, dx, dy, dz

        return rhs


# ------------------------------------------------------------------------------------------------------------
# The laws as plain functions on floats and arrays: written once, called by the Python classes (uncompiled, or
# compiled by gameflight.sim.compiled) and by the compiled engine (gameflight.sim.kernel). No Python object
# inside, outputs preallocated by the caller, so that numba compiles them as they are.

#: the plant's record (one float array, :func:`plant_record`): physics rate (Hz), the rate lags of body x, y, z
#: and the thrust lag (s, 0: none), ground contact (0/1), the thrust bias tau_D (m/s^2), the rate bias omega_D
#: (rad/s, body FLU) and the constant force (world, m/s^2) of the disturbance
PP_PHYS_HZ = 0
PP_T_WX = 1
PP_T_WY = 2
PP_T_WZ = 3
PP_T_T = 4
PP_GROUND = 5
PP_TAU_BIAS = 6
PP_BX = 7
PP_BY = 8
PP_BZ = 9
PP_FX = 10
PP_FY = 11
PP_FZ = 12
N_PP = 13


def rhs_base(tau, wx, wy, wz, qw, qx, qy, qz, g):
    """Eq. (1b) without a_D and (1c): (ax, ay, az, qw', qx', qy', qz') for the thrust tau (m/s^2) and the body
    rates (rad/s, body FLU), each with its bias already added."""
    ox = 0.5 * wx  # q' = 1/2 [Q^T; W] omega
    oy = 0.5 * wy
    oz = 0.5 * wz
    # z_B(q), third column of R(q)
    ax = tau * (2.0 * (qx * qz + qw * qy))
    ay = tau * (2.0 * (qy * qz - qw * qx))
    az = tau * (qw * qw - qx * qx - qy * qy + qz * qz) - g
    return (
        ax,
        ay,
        az,
        -qx * ox - qy * oy - qz * oz,
        qw * ox - qz * oy + qy * oz,
        qz * ox + qw * oy - qx * oz,
        -qy * ox + qx * oy + qw * oz,
    )


def drag_acceleration(d0, d1, d2, ux, uy, uz, qw, qx, qy, qz):
    """:class:`DragForm`'s law: -R(q) D R(q)^T u (world, m/s^2) for the air velocity u (world, m/s) and
    D = diag(d0, d1, d2) (1/s, body axes)."""
    r00 = qw * qw + qx * qx - qy * qy - qz * qz
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = qw * qw - qx * qx + qy * qy - qz * qz
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = qw * qw - qx * qx - qy * qy + qz * qz
    # body-frame air velocity R^T u, scaled by D, rotated back
    b0 = d0 * (r00 * ux + r10 * uy + r20 * uz)
    b1 = d1 * (r01 * ux + r11 * uy + r21 * uz)
    b2 = d2 * (r02 * ux + r12 * uy + r22 * uz)
    return (
        -(r00 * b0 + r01 * b1 + r02 * b2),
        -(r10 * b0 + r11 * b1 + r12 * b2),
        -(r20 * b0 + r21 * b1 + r22 * b2),
    )


def oscillation_acceleration(t, ax, ay, az, omega, phase):
    """:class:`OscillationForm`'s law: (ax, ay, az) sin(omega t + phase) (world, m/s^2)."""
    s = math.sin(omega * t + phase)
    return ax * s, ay * s, az * s


def forms_rhs(t, vx, vy, vz, qw, qx, qy, qz, tau, wx, wy, wz, g, pp, drag, gw, nd, osc, no):
    """Eq. (1b), (1c) with a disturbance packed by :func:`pack_forms`: (ax, ay, az, qw', qx', qy', qz').

    ``pp`` the plant's record (its biases and constant force), ``drag`` (ND, 6) [D, w0] of which the first
    ``nd`` rows, ``gw`` (ND, 3) each drag term's gust velocity at t, ``osc`` (NO, 5) [A, omega, phase]."""
    ax, ay, az, dw, dx, dy, dz = rhs_base(
        tau + pp[PP_TAU_BIAS], wx + pp[PP_BX], wy + pp[PP_BY], wz + pp[PP_BZ], qw, qx, qy, qz, g
    )
    for i in range(nd):
        ex, ey, ez = drag_acceleration(
            drag[i, 0], drag[i, 1], drag[i, 2],
            vx - drag[i, 3] - gw[i, 0], vy - drag[i, 4] - gw[i, 1], vz - drag[i, 5] - gw[i, 2],
            qw, qx, qy, qz,
        )  # fmt: skip
        ax += ex
        ay += ey
        az += ez
    if pp[PP_FX] != 0.0 or pp[PP_FY] != 0.0 or pp[PP_FZ] != 0.0:
        ax += pp[PP_FX]
        ay += pp[PP_FY]
        az += pp[PP_FZ]
    for i in range(no):
        ex, ey, ez = oscillation_acceleration(t, osc[i, 0], osc[i, 1], osc[i, 2], osc[i, 3], osc[i, 4])
        ax += ex
        ay += ey
        az += ez
    return ax, ay, az, dw, dx, dy, dz


def gusts_start(t, h2, gust, ngust, nd, gsc, out):
    """At the start of a plant step (time t, half substep h2): each gust mode's (sin, cos) of its phase
    omega t + phi and of its half-substep advance omega h2 into gsc (4, ND, 3, K); out[i, axis] = the gust
    velocity of drag term i at t (m/s, world): sum_m amp sin(omega t + phi). ``gust`` (ND, 3, K, 3)
    [amp, omega, phase], ``ngust`` (ND,) the modes of each term."""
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


def gusts_advance(gust, ngust, nd, gsc, half, full):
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


def rk4_substeps(x, t, n, h, tau_c, wxc, wyc, wzc, pp, g, drag, gust, ngust, nd, osc, no, gbuf, gsc):
    """``n`` RK4 substeps of length ``h`` from time t of eq. (1) (:func:`forms_rhs`) and the actuator lags,
    the clipped command (tau_c m/s^2, omega_c rad/s body) held; x (14,) [p, v, q, omega_a, tau_a] in place.

    The lags (the plant's record ``pp``) are linear with a held input, so their stage values are computed
    alongside; an axis without a lag has its command as its actual value. The quaternion is renormalised
    and the ground (``pp[PP_GROUND]``: the vehicle cannot sink below z = 0) applied after each substep.
    ``gbuf`` (3, ND, 3), ``gsc`` (4, ND, 3, K): the gusts' scratch (:func:`gusts_start`)."""
    t_wx, t_wy, t_wz, t_t = pp[PP_T_WX], pp[PP_T_WY], pp[PP_T_WZ], pp[PP_T_T]
    lag_w = t_wx > 0.0 or t_wy > 0.0 or t_wz > 0.0
    lag_t = t_t > 0.0
    # per axis; an axis without a lag has inv 0 and starts at its command, so it stays there
    inv_x = 1.0 / t_wx if t_wx > 0.0 else 0.0
    inv_y = 1.0 / t_wy if t_wy > 0.0 else 0.0
    inv_z = 1.0 / t_wz if t_wz > 0.0 else 0.0
    inv_t = 1.0 / t_t if lag_t else 0.0
    ground = pp[PP_GROUND] != 0.0
    px, py, pz = x[0], x[1], x[2]
    vx, vy, vz = x[3], x[4], x[5]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz, ta = x[10], x[11], x[12], x[13]
    if not t_wx > 0.0:
        wx = wxc
    if not t_wy > 0.0:
        wy = wyc
    if not t_wz > 0.0:
        wz = wzc
    if not lag_t:
        ta = tau_c
    # stage values of the actuators; constant (the command) without lags
    wx2 = wx3 = wx4 = wx
    wy2 = wy3 = wy4 = wy
    wz2 = wz3 = wz4 = wz
    ta2 = ta3 = ta4 = ta
    e1x = e1y = e1z = e2x = e2y = e2z = e3x = e3y = e3z = 0.0
    f1 = f2 = f3 = 0.0
    h2 = 0.5 * h
    h6 = h / 6.0
    gusty = False
    for i in range(nd):
        gusty = gusty or ngust[i] > 0
    if gusty:
        gusts_start(t, h2, gust, ngust, nd, gsc, gbuf[0])
    else:
        gbuf[:, :, :] = 0.0
    for _ in range(n):
        if gusty:
            gusts_advance(gust, ngust, nd, gsc, gbuf[1], gbuf[2])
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
        a1x, a1y, a1z, d1w, d1x, d1y, d1z = forms_rhs(
            t, vx, vy, vz, qw, qx, qy, qz, ta, wx, wy, wz, g, pp, drag, gbuf[0], nd, osc, no
        )
        v2x, v2y, v2z = vx + h2 * a1x, vy + h2 * a1y, vz + h2 * a1z
        a2x, a2y, a2z, d2w, d2x, d2y, d2z = forms_rhs(
            t + h2, v2x, v2y, v2z, qw + h2 * d1w, qx + h2 * d1x, qy + h2 * d1y, qz + h2 * d1z,
            ta2, wx2, wy2, wz2, g, pp, drag, gbuf[1], nd, osc, no,
        )  # fmt: skip
        v3x, v3y, v3z = vx + h2 * a2x, vy + h2 * a2y, vz + h2 * a2z
        a3x, a3y, a3z, d3w, d3x, d3y, d3z = forms_rhs(
            t + h2, v3x, v3y, v3z, qw + h2 * d2w, qx + h2 * d2x, qy + h2 * d2y, qz + h2 * d2z,
            ta3, wx3, wy3, wz3, g, pp, drag, gbuf[1], nd, osc, no,
        )  # fmt: skip
        v4x, v4y, v4z = vx + h * a3x, vy + h * a3y, vz + h * a3z
        a4x, a4y, a4z, d4w, d4x, d4y, d4z = forms_rhs(
            t + h, v4x, v4y, v4z, qw + h * d3w, qx + h * d3x, qy + h * d3y, qz + h * d3z,
            ta4, wx4, wy4, wz4, g, pp, drag, gbuf[2], nd, osc, no,
        )  # fmt: skip
        # combine (p' = v at each stage)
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
    x[0], x[1], x[2] = px, py, pz
    x[3], x[4], x[5] = vx, vy, vz
    x[6], x[7], x[8], x[9] = qw, qx, qy, qz
    x[10], x[11], x[12], x[13] = wx, wy, wz, ta


def rk4_substeps_with(rhs):
    """:func:`rk4_substeps` with ``rhs`` (the signature of :func:`forms_rhs`) in place of :func:`forms_rhs`: the
    same RK4 for a disturbance the packed forms do not hold (a term without :meth:`Term.acceleration_forms`),
    in Python."""
    glb = dict(rk4_substeps.__globals__)
    glb["forms_rhs"] = rhs
    return types.FunctionType(rk4_substeps.__code__, glb, rk4_substeps.__name__)


@dataclass(frozen=True)
class PackedForms:
    """A disturbance's forms as the arrays of :func:`forms_rhs` (built by :func:`pack_forms`, the one place)."""

    drag: np.ndarray  #: (ND, 6) [D (1/s), w0 (m/s)], ND >= 1
    gust: np.ndarray  #: (ND, 3, K, 3) [amp m/s, omega rad/s, phase rad], K >= 1
    ngust: np.ndarray  #: (ND,) int64, the modes of each drag term
    nd: int  #: drag terms in use
    osc: np.ndarray  #: (NO, 5) [A (m/s^2), omega rad/s, phase rad], NO >= 1
    no: int  #: oscillations in use
    force: tuple[float, float, float]  #: the constant forces summed (world, m/s^2)


def pack_forms(forms) -> PackedForms:
    """The arrays of a tuple of :data:`AccelerationForm`."""
    drags = [f for f in forms if isinstance(f, DragForm)]
    oscs = [f for f in forms if isinstance(f, OscillationForm)]
    kmax = max([1] + [len(f.gust_modes[0]) for f in drags])
    drag = np.zeros((max(1, len(drags)), 6))
    gust = np.zeros((max(1, len(drags)), 3, kmax, 3))
    ngust = np.zeros(max(1, len(drags)), dtype=np.int64)
    osc = np.zeros((max(1, len(oscs)), 5))
    force = [0.0, 0.0, 0.0]
    for f in forms:
        if isinstance(f, ForceForm):
            for i in range(3):
                force[i] += f.per_mass_m_s2[i]
        elif not isinstance(f, DragForm | OscillationForm):
            raise TypeError(f"not an acceleration form: {f!r}")
    for i, f in enumerate(drags):
        drag[i, 0:3] = f.d_per_s
        drag[i, 3:6] = f.wind_m_s
        ngust[i] = len(f.gust_modes[0])
        for axis in range(3):
            for m, mode in enumerate(f.gust_modes[axis]):
                gust[i, axis, m] = mode
    for i, f in enumerate(oscs):
        osc[i, 0:3] = f.amplitude_m_s2
        osc[i, 3], osc[i, 4] = f.omega_rad_s, f.phase_rad
    return PackedForms(drag, gust, ngust, len(drags), osc, len(oscs), tuple(force))


def plant_record(
    physics_rate_hz: float,
    rate_time_constants_s: tuple[float, float, float],
    thrust_time_constant_s: float,
    ground: bool,
    disturbance: Disturbance,
    force: tuple[float, float, float],
) -> np.ndarray:
    """The plant's record (N_PP,) (the ``PP_*`` columns): the one place it is built."""
    pp = np.zeros(N_PP)
    pp[PP_PHYS_HZ] = physics_rate_hz
    pp[PP_T_WX], pp[PP_T_WY], pp[PP_T_WZ] = rate_time_constants_s
    pp[PP_T_T] = thrust_time_constant_s
    pp[PP_GROUND] = float(bool(ground))
    pp[PP_TAU_BIAS] = disturbance.thrust_bias_m_s2
    pp[PP_BX], pp[PP_BY], pp[PP_BZ] = disturbance.rate_bias_rad_s
    pp[PP_FX], pp[PP_FY], pp[PP_FZ] = force
    return pp
