"""The Python cost of fly's tick, without a link: pose conversion (NED/FRD -> ENU/FLU), the hover-throttle
measurement, the game's command (eq. 23, with the disturbance observer), the shaper, and the nominal the log row
takes after the send. Viviani, 200 Hz, 5 repetitions of 2000 ticks; min and median per tick.

Run:  .venv/bin/python benchmarks/bench_fly_tick.py

Compare checkouts in the same run (the machine is shared; a figure alone says little).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from gameflight import frames
from gameflight.config.mission import load_mission
from gameflight.core.controller import GameController
from gameflight.flight.failsafe import SetpointShaper
from gameflight.planner import plan
from gameflight.services.fly import flight_config

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    mission = load_mission(ROOT / "missions" / "viviani.yaml")
    schedule = plan(mission)
    cfg = flight_config(mission)
    controller = GameController(schedule, dt=1 / 200, disturbance_observer=cfg.disturbance_observer.build(mission.g))
    tmap = cfg.hover_estimator.build(mission.vehicle_config.thrust.hover(None), mission.g)
    shaper = SetpointShaper(mission.vehicle_config, None, mission.g, thrust_map=tmap)
    q_ned_frd = frames.q_enu_flu_to_ned_frd(np.array([1.0, 0.0, 0.0, 0.0]))
    per_tick = []
    for _ in range(5):
        n = 2000
        t0 = time.perf_counter()
        for k in range(n):
            t = 2.0 + k / 200
            x = schedule.at(t)[1]
            q = frames.q_ned_frd_to_enu_flu(q_ned_frd)
            p = frames.ned_to_enu(frames.enu_to_ned(x[0:3] + 0.01))
            tmap.measure(t, p, x[3:6])
            sp = shaper.shape(controller.command(t, p, x[3:6], q))
            tmap.sent(t, sp.thrust_norm, q)
            controller.nominal(t)  # the log row's X*, after the send
        per_tick.append((time.perf_counter() - t0) / n)
    per_tick.sort()
    print(f"fly tick (Python): min {1e6 * per_tick[0]:.0f} us, median {1e6 * per_tick[2]:.0f} us per tick")


if __name__ == "__main__":
    main()
