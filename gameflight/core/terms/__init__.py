"""Disturbance terms of eq. (1), one module per kind; the interface is :class:`gameflight.core.dynamics.Term`.

Importing this package imports every module in it, so every term class that
declares a ``key`` is in :data:`~gameflight.core.dynamics.TERM_KINDS` (the
mission terms of :mod:`gameflight.config.disturbance`): a new term is one new
module here, listed nowhere else.
"""

import importlib
import pkgutil

for _module in sorted(m.name for m in pkgutil.iter_modules(__path__)):
    importlib.import_module(f"{__name__}.{_module}")
