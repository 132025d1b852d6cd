"""Position and yaw references Gamma(t) = [x*, y*, z*, psi*] (paper section II), one module per kind.

:mod:`~gameflight.core.references.base` holds the interfaces (:class:`RefSample`,
:class:`PositionPath`, :class:`YawPolicy`, :class:`Reference`), the default
:class:`ConstantYaw` and the helpers the paths share. Each path kind has its
own module (Table 1's ``viviani`` among them), the yaw policies are in ``yaw``,
the braked stop and hover in ``terminal_hold``. Import a kind from its module
(``from gameflight.core.references.circle import Circle``); the base names are
re-exported here. Outside [0, duration] the periodic curves continue their
closed form and the rest-to-rest paths hold their end points with zero
derivatives. No file I/O here: the CSV reader is :mod:`gameflight.config.csv_reference`.

Importing this package imports every module in it, so every path class that
declares a ``kind`` is in :data:`~gameflight.core.references.base.PATH_KINDS`
(the mission kinds of :mod:`gameflight.config.references`): a new kind is one
new module here, listed nowhere else.
"""

import importlib
import pkgutil

from gameflight.core.references.base import (
    PATH_KINDS,
    ConstantYaw,
    PositionPath,
    Reference,
    RefSample,
    WithDuration,
    YawPolicy,
)

__all__ = ["RefSample", "PositionPath", "YawPolicy", "ConstantYaw", "Reference", "WithDuration", "PATH_KINDS"]

for _module in sorted(m.name for m in pkgutil.iter_modules(__path__)):
    importlib.import_module(f"{__name__}.{_module}")
