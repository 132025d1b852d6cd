"""The compiled kernel: compiled once per environment, by one process, and loaded once per process.

numba's ``cache=True`` compiles :mod:`gameflight.sim.kernel` the first time it is called in an environment
(tens of seconds on 2 cores) and writes the machine code beside the source. Processes that start at once
in a fresh environment (two pytest-xdist workers, a campaign's worker processes, two terminals) would each
compile it, at the same time, each slower for the other. :func:`ensure_compiled` takes an inter-process
file lock around the first call: exactly one process compiles, the others wait for the lock and then load
what it cached. A compile that fails raises :class:`~gameflight.errors.EngineError` with numba's reason,
once; later calls in the same process raise the same error at once instead of compiling again.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from contextlib import contextmanager
from typing import Optional

import numpy as np

from gameflight.config.plant import PlantConfig
from gameflight.core.state import State
from gameflight.errors import EngineError
from gameflight.planner import warm_entry_solver
from gameflight.sim import kernel
from gameflight.sim.plant import Plant

__all__ = ["ensure_compiled", "mark_failed", "lock_path"]

#: None: not yet loaded in this process; True: loaded; a string: the compile failed, with this message
_STATE: object = None


def lock_path() -> str:
    """The lock file of this environment's kernel cache (one per kernel source file, in the temporary folder:
    always writable, unlike an installed package's folder)."""
    key = hashlib.sha256(os.path.abspath(kernel.__file__).encode()).hexdigest()[:16]
    return os.path.join(tempfile.gettempdir(), f"gameflight-kernel-{key}.lock")


@contextmanager
def _exclusive(notify: Optional[Callable[[str], None]]):
    try:
        import fcntl
    except ImportError:  # no POSIX locks (Windows): numba's own cache handling, no coordination
        yield
        return
    with open(lock_path(), "a+") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            if notify is not None:
                notify("wait")
            fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def ensure_compiled(notify: Optional[Callable[[str], None]] = None) -> None:
    """Load the compiled kernel in this process, compiling it first if this environment has no cache of it.

    ``notify("compile")`` is called before a compile, ``notify("wait")`` when another process holds the
    lock (it is compiling). Raises :class:`EngineError` when numba cannot compile the kernel.
    """
    global _STATE
    if _STATE is True:
        return
    if isinstance(_STATE, str):
        raise EngineError(_STATE)
    if kernel.compiled_in_cache():  # the common case: load, no lock (loads need no turn-taking)
        _load(plant=False)
        return
    with _exclusive(notify):
        if notify is not None and not kernel.compiled_in_cache():  # not compiled by the one we waited for
            notify("compile")
        _load(plant=True)


def _load(plant: bool) -> None:
    global _STATE
    try:
        kernel.warm_up()
        if plant:
            # compiling: the plant's compiled RK4 too, under the lock, with the plant's own argument types (the
            # simulated vehicle's, `sitl --mavlink`). From a cache a Plant loads it itself when it is built
            # (sim/plant.py, ``warm``), never inside a real-time loop; a command that flies only the engine
            # does not load it (0.3 s)
            Plant(PlantConfig(), State(np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])))
            # and fly's entry solver (planner.warm_entry_solver): compiled at the first entry otherwise, 10-20 s
            # inside whichever flight or test plans one first (and in two processes at once)
            warm_entry_solver()
    except Exception as exc:  # numba's errors are many classes; what the user needs is its reason
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        mark_failed(f"the SITL engine failed to compile (numba): {type(exc).__name__}: {first}")
        raise EngineError(_STATE) from exc
    _STATE = True


def mark_failed(message: str) -> None:
    """Record that the kernel cannot be compiled here: every later :func:`ensure_compiled` raises ``message``
    (a process that learnt it from the one that tried, e.g. a test worker, does not try again)."""
    global _STATE
    _STATE = message
