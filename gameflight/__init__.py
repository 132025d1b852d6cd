"""gameflight: robust multicopter trajectory tracking by a linear-quadratic game.

The public Python API (imported lazily, so ``import gameflight`` is cheap)::

    import gameflight
    mission = gameflight.load_mission("missions/viviani.yaml")
    schedule = gameflight.plan(mission)          # gameflight.core.schedule.Schedule
    schedule.save("viviani.npz")
    ctrl = gameflight.GameController(schedule)
    tau, omega = ctrl.command(t, p, v, q)        # eq. (23), paper frames
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["load_mission", "plan", "Schedule", "GameController", "__version__"]


def __getattr__(name: str):
    if name == "load_mission":
        from gameflight.config.mission import load_mission

        return load_mission
    if name == "plan":
        from gameflight.planner import plan

        return plan
    if name == "Schedule":
        from gameflight.core.schedule import Schedule

        return Schedule
    if name == "GameController":
        from gameflight.core.controller import GameController

        return GameController
    raise AttributeError(f"module 'gameflight' has no attribute {name!r}")
