"""SITL speed: wall time per simulated second of one flight, and a 100-flight sweep on 2 cores.

Targets (issue 3): one 16 s flight at least 50x faster than real time; a
100-flight sweep in under 30 s with 2 worker processes. Issue 12: one flight
(``gameflight sitl missions/viviani.yaml``, the engine with B = 1) at least 200x.

Run:  .venv/bin/python benchmarks/bench_sitl.py [--repeats 5] [--workers 2]

The single flight is the game controller on missions/viviani.yaml (no
disturbance), on missions/viviani_drag.yaml (drag + rate bias) and on missions/viviani_thrust.yaml (a vehicle
that is not its file: the throttle path, the hover-throttle estimate and the disturbance observer), controller
200 Hz, plant RK4 at 1 kHz; the plan is made once, outside the timing, and the
best and median of the repeats are printed (the whole ``simulate`` call, which builds the
controller and its end hold, and the flight loop alone, the figure ``gameflight sitl`` prints):
for :func:`gameflight.sim.flight.simulate`
(the compiled engine, B = 1; the kernel loaded before the timing) and, as the
baseline in the same run, the per-flight path it replaced
(:func:`gameflight.sim.reference.simulate_reference`). The sweep flies
missions/viviani_drag.yaml over 10 alphas (3e-4 to 0.1) x 10 betas (inf, 0.3 to 100):
100 distinct (alpha, beta) pairs, all solvable, each planned in its worker
(planning is part of the sweep time), timed from submission to the last row.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def bench_flight(mission_file: str, repeats: int, reference: bool = False) -> dict:
    from gameflight.config.mission import load_mission
    from gameflight.planner import plan
    from gameflight.sim.flight import simulate as engine
    from gameflight.sim.reference import simulate_reference
    from gameflight.sim.world import make_controller, sitl_disturbance_observer

    simulate = simulate_reference if reference else engine
    m = load_mission(ROOT / "missions" / mission_file)
    s = plan(m)

    def game():  # as `gameflight sitl` builds it: with the disturbance observer where the sitl flies it
        return make_controller("game", s, m, disturbance_observer=sitl_disturbance_observer(m, m.sitl))

    simulate(m, s, game(), duration=1.0)  # warm caches
    walls, flight_walls = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = simulate(m, s, game())
        walls.append(time.perf_counter() - t0)
        flight_walls.append(r.wall_time_s)
    dur = float(r.t[-1])
    return {
        "mission": mission_file,
        "path": "per-flight" if reference else r.meta["engine"],
        "sim_s": dur,
        "best_wall_s": min(walls),
        "median_wall_s": statistics.median(walls),
        "best_speed": dur / min(walls),
        "median_speed": dur / statistics.median(walls),
        # what `gameflight sitl` prints: the flight loop alone (the engine's kernel, or the per-flight loop), without
        # building the controller (the end hold's Riccati solve), the world and the result
        "flight_best_speed": dur / min(flight_walls),
        "flight_median_speed": dur / statistics.median(flight_walls),
        "max_error_6_14_cm": r.summary(window=(6.0, 14.0)).max_error_m * 100,
        "max_error_m": r.summary().max_error_m,
    }


def bench_sweep(workers: int) -> dict:
    from gameflight.sim.sweep import SweepSpec, run_sweep

    # every pair has beta > alpha, so all 100 are planned and flown (none refused)
    alphas = tuple(float(a) for a in np.logspace(-3.5, -1, 10))
    betas = (math.inf,) + tuple(float(b) for b in np.logspace(-0.5, 2, 9))
    spec = SweepSpec(mission_path=str(ROOT / "missions" / "viviani_drag.yaml"), alphas=alphas, betas=betas)
    t0 = time.perf_counter()
    rows = run_sweep(spec, workers=workers)
    wall = time.perf_counter() - t0
    ok = [r for r in rows if r["status"] == "ok"]
    return {
        "flights": len(rows),
        "flown": len(ok),
        "refused": len(rows) - len(ok),
        "wall_s": wall,
        "workers": workers,
        "mean_plan_s": statistics.mean(r["plan_time_s"] for r in ok) if ok else math.nan,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-sweep", action="store_true")
    args = ap.parse_args()
    for f in ("viviani.yaml", "viviani_drag.yaml", "viviani_thrust.yaml"):
        for reference in (False, True):
            b = bench_flight(f, args.repeats, reference)
            print(
                f"one flight {b['mission']} ({b['path']}): {b['sim_s']:.1f} s simulated in {b['best_wall_s']:.3f} s "
                f"best / {b['median_wall_s']:.3f} s median wall -> {b['best_speed']:.0f}x / "
                f"{b['median_speed']:.0f}x real time ({b['best_wall_s'] / b['sim_s'] * 1e3:.2f} ms wall per simulated "
                f"s; target >= 200x); the flight loop alone (as `gameflight sitl` prints it) "
                f"{b['flight_best_speed']:.0f}x / {b['flight_median_speed']:.0f}x; max error [6, 14] s "
                f"{b['max_error_6_14_cm']:.3f} cm, "
                f"max error {b['max_error_m']!r} m"
            )
    if not args.no_sweep:
        s = bench_sweep(args.workers)
        print(
            f"sweep: {s['flights']} flights ({s['flown']} flown, {s['refused']} refused: no saddle point) "
            "over 10 alpha x 10 beta "
            f"on {s['workers']} workers in {s['wall_s']:.1f} s wall (target < 30 s); "
            f"mean plan time {s['mean_plan_s']:.3f} s"
        )


if __name__ == "__main__":
    main()
