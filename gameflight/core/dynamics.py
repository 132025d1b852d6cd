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
            tau = tau + tb
            ox, oy, oz = 0.5 * (wx + bx), 0.5 * (wy + by), 0.5 * (wz + bz)  # q' = 1/2 [Q^T; W] omega
            # z_B(q), third column of R(q)
            ax = tau * (2.0 * (qx * qz + qw * qy))
            ay = tau * (2.0 * (qy * qz - qw * qx))
            az = tau * (qw * qw - qx * qx - qy * qy + qz * qz) - g
            if a_first is not None:
                dx, dy, dz = a_first(t, vx, vy, vz, qw, qx, qy, qz)
                ax += dx
                ay += dy
                az += dz
                for a_term in a_rest:
                    dx, dy, dz = a_term(t, vx, vy, vz, qw, qx, qy, qz)
                    ax += dx
                    ay += dy
                    az += dz
            return (
                ax,
                ay,
                az,
                -qx * ox - qy * oy - qz * oz,
                qw * ox - qz * oy + qy * oz,
                qz * ox + qw * oy - qx * oz,
                -qy * ox + qx * oy + qw * oz,
            )

        return rhs
