"""The laws of :mod:`gameflight.core`, compiled once by numba: the engine's and the simulated vehicle's building blocks.

Each law is written once, as a plain function on floats and arrays in its module of
:mod:`gameflight.core` (which imports no numba); here each is compiled as it is
(``njit(cache=True)``), the laws it calls bound to their compiled versions, so that
:mod:`gameflight.sim.kernel` (B flights stepped together) and the classes that fly one vehicle
(:class:`gameflight.sim.plant.Plant`) call the same machine code, and core's classes call the same
function uncompiled.

numba's cache checks only the source file of the function it compiled, not the files of the
functions it calls: a law edited in core would leave the kernel's cached machine code stale. So the
sources of every module compiled from are hashed at import, and when the hash differs from the one
recorded beside the cache the compiled files of those modules and of the kernel are removed (they
compile again, once).
"""

from __future__ import annotations

import hashlib
import types
from pathlib import Path

from numba import njit

from gameflight.core import controller, disturbance_observer, dynamics, estimation, hover_thrust, thrust_map

__all__ = [
    "compile_law",
    "rk4_substeps",
    "forms_rhs",
    "game_nominal",
    "game_command",
    "integrate_xi",
    "shift_nominal",
    "observer_step",
    "observer_sent",
    "hover_status",
    "hover_update",
    "map_sent",
    "map_measure",
    "sg_push",
    "sg_velocity",
    "SOURCES",
]

#: the modules whose functions are compiled here or in :mod:`gameflight.sim.kernel`
SOURCES = tuple(
    Path(m.__file__) for m in (dynamics, controller, disturbance_observer, hover_thrust, estimation, thrust_map)
) + (
    Path(__file__),
    Path(__file__).with_name("kernel.py"),
)


def _drop_stale_caches() -> None:
    digest = hashlib.sha1()
    for path in SOURCES:
        try:
            digest.update(path.read_bytes())
        except OSError:
            return  # a source we cannot read: numba's own checks only
    stamp = digest.hexdigest()
    record = Path(__file__).parent / "__pycache__" / "laws.stamp"
    try:
        if record.exists() and record.read_text() == stamp:
            return
        for path in SOURCES:
            cache = path.parent / "__pycache__"
            for pattern in (f"{path.stem}.*.nbi", f"{path.stem}.*.nbc"):
                for stale in cache.glob(pattern):
                    stale.unlink(missing_ok=True)
        record.parent.mkdir(exist_ok=True)
        record.write_text(stamp)
    except OSError:  # a read-only install: numba caches elsewhere, and the sources do not change there
        return


_drop_stale_caches()


def compile_law(fn, **callees):
    """``njit(cache=True)`` of the plain function ``fn`` with the names in ``callees`` bound to compiled laws
    (the function itself is not changed: core keeps calling its Python callees)."""
    glb = dict(fn.__globals__)
    glb.update(callees)
    copy = types.FunctionType(fn.__code__, glb, fn.__name__, fn.__defaults__, fn.__closure__)
    copy.__qualname__ = fn.__qualname__
    copy.__module__ = fn.__module__
    copy.__doc__ = fn.__doc__
    return njit(cache=True)(copy)


_rhs_base = compile_law(dynamics.rhs_base)
_drag = compile_law(dynamics.drag_acceleration)
_osc = compile_law(dynamics.oscillation_acceleration)
forms_rhs = compile_law(dynamics.forms_rhs, rhs_base=_rhs_base, drag_acceleration=_drag, oscillation_acceleration=_osc)
_gusts_start = compile_law(dynamics.gusts_start)
_gusts_advance = compile_law(dynamics.gusts_advance)
rk4_substeps = compile_law(
    dynamics.rk4_substeps, forms_rhs=forms_rhs, gusts_start=_gusts_start, gusts_advance=_gusts_advance
)

# the game (eq. 23) with its blocks
game_nominal = compile_law(controller.game_nominal)
game_command = compile_law(controller.game_command)
integrate_xi = compile_law(controller.integrate_xi)
shift_nominal = compile_law(disturbance_observer.shift_nominal)
observer_step = compile_law(disturbance_observer.observer_step)
observer_sent = compile_law(disturbance_observer.observer_sent)

# the hover-thrust Kalman filter
hover_status = compile_law(hover_thrust.hover_status)
hover_update = compile_law(hover_thrust.hover_update)

# the thrust map's measurement
map_sent = compile_law(thrust_map.map_sent)
map_measure = compile_law(thrust_map.map_measure, hover_update=hover_update, hover_status=hover_status)

# the one velocity estimator (Savitzky-Golay)
sg_push = compile_law(estimation.sg_push)
sg_velocity = compile_law(estimation.sg_velocity, polyfit_velocity=compile_law(estimation.polyfit_velocity))
