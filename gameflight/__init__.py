"""gameflight: robust multicopter trajectory tracking by a linear-quadratic game.

The public Python API (imported lazily, so ``import gameflight`` is cheap)::

    import gameflight
    mission = gameflight.load_mission("missions/viviani.yaml")
    schedule = gameflight.plan(mission)          # gameflight.core.schedule.Schedule
    schedule.save("viviani.npz")
    ctrl = gameflight.GameController(schedule)
    tau, omega = ctrl.command(t, p, v, q)        # eq. (23), paper frames: the paper's game alone

    fly = gameflight.fly_controller(mission, p=[0.0, 0.0, 0.0])   # what `gameflight fly` flies from there:
    tau, omega = fly.command(t, p, v, q)         # planned entry, disturbance observer, hover estimate, shaper
"""

from __future__ import annotations

from gameflight._version import __version__

__all__ = ["load_mission", "plan", "Schedule", "GameController", "fly_controller", "FlyController", "__version__"]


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
    if name in ("fly_controller", "FlyController"):
        from gameflight.flight import controller

        return getattr(controller, name)
    raise AttributeError(f"module 'gameflight' has no attribute {name!r}")
