"""Figures of the RotorPy plant (issue 9, part 5): the Viviani mission flown on RotorPy's Multirotor.

Usage: python benchmarks/rotorpy_plant_figures.py [--quick]

Prints, for the game controller (and the geometric baseline) on gameflight's
own plant and on RotorPyPlant, the max and RMS position error over
[6, 14] s, from the reference start X*(0) (and from rest at the origin, the
mission's start), aero off / aero on with a 3 m/s wind along +x. One core,
about 25 s of wall time per RotorPy flight at 1 kHz.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from gameflight.config.mission import load_mission
from gameflight.config.plant import PlantConfig, RotorPyPlantConfig
from gameflight.config.sitl import InitialState
from gameflight.planner import plan
from gameflight.sim.flight import simulate
from gameflight.sim.world import make_controller

ROOT = Path(__file__).resolve().parents[1]


def window_errors(result, lo=6.0, hi=14.0):
    e = result.position_error
    m = (result.t >= lo - 1e-9) & (result.t <= hi + 1e-9)
    return float(np.max(e[m])), float(np.sqrt(np.mean(e[m] ** 2)))


def main(quick: bool = False) -> None:
    mission = load_mission(ROOT / "missions" / "viviani.yaml")
    schedule = plan(mission)
    x0 = schedule.x_nom[0]
    ref_start = InitialState(position=tuple(x0[0:3]), velocity=tuple(x0[3:6]), quaternion=tuple(x0[6:10]))
    cases = [
        ("gameflight Plant, no lag", PlantConfig()),
        ("gameflight Plant, rate lag 30 ms", PlantConfig(rate_time_constant_s=0.03)),
        ("RotorPy aero off", RotorPyPlantConfig(aero=False)),
        ("RotorPy aero on, no wind", RotorPyPlantConfig(aero=True)),
        ("RotorPy aero on, wind 3 m/s +x", RotorPyPlantConfig(aero=True, wind_m_s=(3.0, 0.0, 0.0))),
    ]
    controllers = ["game"] if quick else ["game", "geometric"]
    starts = [("X*(0)", ref_start)] if quick else [("X*(0)", ref_start), ("rest at origin", mission.sitl.initial_state)]
    print(f"{'start':15s} {'controller':10s} {'plant':34s} {'max [6,14] cm':>13s} {'rms cm':>7s} {'wall s':>7s} extra")
    for start_name, start in starts:
        for ctrl in controllers:
            for name, pc in cases:
                sitl = mission.sitl.model_copy(update={"plant": pc, "initial_state": start})
                t0 = time.perf_counter()
                res = simulate(mission, schedule, make_controller(ctrl, schedule, mission), sitl=sitl)
                wall = time.perf_counter() - t0
                emax, erms = window_errors(res)
                sat = res.saturation_time_by_channel()
                extra = f"sat {sum(sat.values()):.2f} s"
                print(
                    f"{start_name:15s} {ctrl:10s} {name:34s} {emax * 100:13.2f} {erms * 100:7.2f} {wall:7.1f} {extra}",
                    flush=True,
                )


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
