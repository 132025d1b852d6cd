"""Position and yaw references Gamma(t) = [x*, y*, z*, psi*] (paper section II), one module per kind.

:mod:`~gameflight.core.references.base` holds the interfaces (:class:`RefSample`,
:class:`PositionPath`, :class:`YawPolicy`, :class:`Reference`), the default
:class:`ConstantYaw` and the helpers the paths share. Each path kind has its
own module (Table 1's ``viviani`` among them; the mission kinds are the specs
of :mod:`gameflight.config.references`), the yaw policies are in ``yaw``, the
braked stop and hover in ``terminal_hold``. Import a kind from its module
(``from gameflight.core.references.circle import Circle``); the base names are
re-exported here. Outside [0, duration] the periodic curves continue their
closed form and the rest-to-rest paths hold their end points with zero
derivatives. No file I/O here: the CSV reader is :mod:`gameflight.config.csv_reference`.
"""

from gameflight.core.references.base import (
    ConstantYaw,
    PositionPath,
    Reference,
    RefSample,
    WithDuration,
    YawPolicy,
)

__all__ = ["RefSample", "PositionPath", "YawPolicy", "ConstantYaw", "Reference", "WithDuration"]
