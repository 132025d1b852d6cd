"""Disturbance terms of eq. (1), one module per kind; the interface is :class:`gameflight.core.dynamics.Term`."""
