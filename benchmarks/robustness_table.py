"""docs/robustness.md's table: each condition of issue 9 against each controller, same plant and seed.

Rows: a vehicle that is not the model (missions/viviani.yaml's Viviani curve, quad_690g's file):

- thrust error: the true hover throttle 0.5, the vehicle file 0.35, MPC_THR_HOVER reporting 0.42;
- sag: the file's 0.35 is true at the start and rises 0.004 per second (battery sag);
- lag: the body rates follow the setpoints through a 40 ms first-order lag;
- drag + wind: rotor drag D = diag(0.5, 0.5, 0.2) 1/s on the air-relative velocity, a 1.2 m/s wind along x;
- all together: the four at once (issue 9's condition B);

and on RotorPy's Multirotor (missions/viviani_rotorpy.yaml: its own motors, 30 ms rate loop and aerodynamics):
no wind, a 3 m/s wind (condition C), and the wind with the thrust error and the sag.

Columns: the paper's game (10 states, the vehicle file's thrust map), each extension alone (the hover-throttle
estimate, the integral, the rate-lag-aware game, the disturbance observer), fly's defaults (the paper's game with
the hover estimate and the observer: what ``gameflight fly missions/viviani.yaml`` flies), all of them, and the
geometric and cascade baselines (with the hover estimate: the thrust map is fly's, not the controller's).
The figure is the max position error over [6, 14] s of the in-process ``sitl`` (seed 0); a flight that leaves
the curve by more than a metre is marked "diverges".

    python benchmarks/robustness_table.py              # both tables (3 to 15 minutes, with the load)
    python benchmarks/robustness_table.py --no-rotorpy # the built-in plant only
    python benchmarks/robustness_table.py --bandwidths 2,4,8   # fly's defaults against the observer's bandwidth
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gameflight.config.disturbance import DisturbanceConfig  # noqa: E402
from gameflight.config.fly import DisturbanceObserverConfig  # noqa: E402
from gameflight.config.mission import IntegralSpec, load_mission  # noqa: E402
from gameflight.config.plant import PlantConfig  # noqa: E402
from gameflight.config.sitl import VehicleTruth  # noqa: E402
from gameflight.errors import GameflightError  # noqa: E402
from gameflight.planner import plan  # noqa: E402
from gameflight.sim.flight import simulate  # noqa: E402
from gameflight.sim.world import make_controller, sitl_disturbance_observer  # noqa: E402

THRUST_ERROR = {"hover_throttle": 0.5, "reported_hover_throttle": 0.42}
SAG = {"hover_sag_per_s": 0.004}
LAG_S = 0.04
DRAG_WIND = DisturbanceConfig.model_validate(
    {"drag": {"d_per_s": [0.5, 0.5, 0.2]}, "wind": {"velocity_m_s": [1.2, 0.0, 0.0]}}
)

#: condition -> (truth fields, rate lag s, disturbance)
CONDITIONS = {
    "thrust error": (THRUST_ERROR, 0.0, None),
    "sag": ({"hover_throttle": 0.35, **SAG}, 0.0, None),
    "lag": (None, LAG_S, None),
    "drag + wind": (None, 0.0, DRAG_WIND),
    "all together": ({**THRUST_ERROR, **SAG}, LAG_S, DRAG_WIND),
}
#: RotorPy condition -> (truth fields, wind m/s)
ROTORPY_CONDITIONS = {
    "RotorPy, no wind": (None, (0.0, 0.0, 0.0)),
    "RotorPy, 3 m/s wind": (None, (3.0, 0.0, 0.0)),
    "RotorPy, wind + thrust error + sag": ({**THRUST_ERROR, **SAG}, (3.0, 0.0, 0.0)),
}
#: column -> (controller, hover estimate, integral, rate-lag-aware, disturbance observer)
COLUMNS = {
    "paper's game": ("game", False, False, False, False),
    "+ hover estimate": ("game", True, False, False, False),
    "+ integral": ("game", False, True, False, False),
    "+ lag-aware": ("game", False, False, True, False),
    "+ observer": ("game", False, False, False, True),
    "fly's defaults": ("game", True, False, False, True),
    "all of them": ("game", True, True, True, True),
    "geometric": ("geometric", True, False, False, False),
    "cascade": ("cascade", True, False, False, False),
}
WINDOW_S = (6.0, 14.0)
DIVERGED_M = 1.0


def flight(mission, column: str) -> str:
    """The max error over WINDOW_S of one flight, as the table prints it."""
    controller, hover, integral, lag, observer = COLUMNS[column]
    m = mission.model_copy(
        update={
            "game": mission.game.model_copy(
                update={"integral": IntegralSpec() if integral else None, "rate_lag": bool(lag)}
            )
        }
    )
    try:
        sched = plan(m)
        obs = sitl_disturbance_observer(m, m.sitl, observer) if controller == "game" else None
        r = simulate(m, sched, make_controller(controller, sched, m, disturbance_observer=obs), hover_estimator=hover)
    except GameflightError as exc:
        return f"refused ({type(exc).__name__})"
    w = (r.t >= WINDOW_S[0]) & (r.t <= WINDOW_S[1])
    err = float(r.position_error[w].max())
    if not math.isfinite(err) or err > DIVERGED_M:
        return f"diverges ({err:.0f} m)" if math.isfinite(err) else "diverges"
    return f"{100 * err:.2f}"


def with_sitl(mission, truth, plant, disturbance):
    update = {"plant": plant, "vehicle_truth": VehicleTruth(**truth) if truth else None}
    if disturbance is not None:
        update["disturbance"] = disturbance
    return mission.model_copy(update={"sitl": mission.sitl.model_copy(update=update)})


def table(rows: dict) -> None:
    print("| condition | " + " | ".join(COLUMNS) + " |")
    print("|---|" + "---|" * len(COLUMNS))
    for name, mission in rows.items():
        cells = [flight(mission, column) for column in COLUMNS]
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)


def bandwidths(values: list[float], rotorpy: bool) -> None:
    """fly's defaults in conditions A (thrust error + sag + lag), B (all together) and C (RotorPy, 3 m/s wind)."""
    base = load_mission(ROOT / "missions" / "viviani.yaml")
    rows = {
        "A": with_sitl(base, {**THRUST_ERROR, **SAG}, PlantConfig(rate_time_constant_s=LAG_S), None),
        "B": with_sitl(base, {**THRUST_ERROR, **SAG}, PlantConfig(rate_time_constant_s=LAG_S), DRAG_WIND),
    }
    if rotorpy:
        rows["RotorPy, 3 m/s wind"] = load_mission(ROOT / "missions" / "viviani_rotorpy.yaml")
    print("fly's defaults, max position error over [6, 14] s, cm, against fly.disturbance_observer.bandwidth_rad_s\n")
    print("| w (rad/s) | " + " | ".join(rows) + " |")
    print("|---|" + "---|" * len(rows))
    for w in values:
        cells = []
        for mission in rows.values():
            fly = mission.fly.model_copy(update={"disturbance_observer": DisturbanceObserverConfig(bandwidth_rad_s=w)})
            cells.append(flight(mission.model_copy(update={"fly": fly}), "fly's defaults"))
        print(f"| {w:g} | " + " | ".join(cells) + " |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-rotorpy", action="store_true", help="only the built-in plant")
    ap.add_argument("--bandwidths", default=None, help="comma-separated observer bandwidths (rad/s): that table only")
    args = ap.parse_args()
    if args.bandwidths:
        bandwidths([float(x) for x in args.bandwidths.split(",")], not args.no_rotorpy)
        return
    base = load_mission(ROOT / "missions" / "viviani.yaml")
    print("Max position error over [6, 14] s, cm (in-process sitl, seed 0, missions/viviani.yaml)\n")
    table(
        {
            name: with_sitl(base, truth, PlantConfig(rate_time_constant_s=lag), dist)
            for name, (truth, lag, dist) in CONDITIONS.items()
        }
    )
    if args.no_rotorpy:
        return
    rotorpy = load_mission(ROOT / "missions" / "viviani_rotorpy.yaml")
    print("\nMax position error over [6, 14] s, cm (in-process sitl on RotorPy, aerodynamics on, seed 0)\n")
    table(
        {
            name: with_sitl(rotorpy, truth, rotorpy.sitl.plant.model_copy(update={"wind_m_s": wind}), None)
            for name, (truth, wind) in ROTORPY_CONDITIONS.items()
        }
    )


if __name__ == "__main__":
    main()
