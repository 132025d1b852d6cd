"""The SITL engine: 1000 uncertain Viviani flights, against today's per-flight path on the same flights.

Targets (issue 12): 1000 Viviani flights of 16 s with drawn disturbances in under 60 s on 2 cores (at least
270x real time per core), at least 5x faster than the per-flight path (``simulate`` in a loop) on the same
flights; a 1000-flight batch under 1 GiB.

Run:  .venv/bin/python benchmarks/bench_batch.py [--flights 1000] [--reference 20] [--seed 2026]

The flights (:func:`draw_worlds`, one master seed): missions/viviani.yaml (the game, alpha 0.01, controller
200 Hz, RK4 at 1 kHz, 16 s) with, per flight, a true hover throttle 0.35 (1 + N(0, 0.1)) against the vehicle
file's 0.35 and a battery sag U(0, 0.003)/s (the thrust path with the hover-throttle estimator and the game's
disturbance observer on, as for any world with a truth section), rotor drag
D = diag(U(0.3, 0.7), U(0.2, 0.5), 0) 1/s, a wind U(0, 2) m/s from a direction U(0, 360) deg with gusts of
U(0, 0.5) m/s rms (6 modes, drawn from the flight's seed), and a rate-loop lag U(0.01, 0.05) s.

Measured, in this order:
1. the engine, 1 process: ``simulate_batch(..., keep_series=False)`` on all flights in a fresh interpreter
   (its wall time without the interpreter's start, and its peak RSS from ``resource.getrusage``);
2. the engine, 2 processes of half the flights each, started together: wall time from the first start to the
   last end (interpreters, imports and the kernel's cached load included);
3. the per-flight path (:func:`gameflight.sim.reference.simulate_reference` in a loop, what ``simulate`` was
   before the engine) on ``--reference`` flights spread over the set, in this process: time per flight
   scaled to all flights, and the largest state difference to the engine on those flights.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "viviani.yaml"


def draw_worlds(mission, count: int, seed: int) -> list:
    """``count`` SitlConfigs of the mission, drawn from ``default_rng(seed)`` (module docstring)."""
    from gameflight.config.sitl import SitlConfig

    rng = np.random.default_rng(seed)
    base = mission.sitl.model_dump()
    worlds = []
    for i in range(count):
        wind = rng.uniform(0.0, 2.0)
        heading = rng.uniform(0.0, 2.0 * math.pi)
        spec = dict(
            base,
            seed=int(seed * 100_000 + i),
            vehicle_truth={
                "hover_throttle": float(np.clip(0.35 * (1.0 + 0.1 * rng.standard_normal()), 0.2, 0.6)),
                "hover_sag_per_s": float(rng.uniform(0.0, 0.003)),
            },
            disturbance={
                "drag": {"d_per_s": [float(rng.uniform(0.3, 0.7)), float(rng.uniform(0.2, 0.5)), 0.0]},
                "wind": {
                    "velocity_m_s": [wind * math.cos(heading), wind * math.sin(heading), 0.0],
                    "gusts": {"rms_m_s": float(rng.uniform(0.0, 0.5)), "modes": 6},
                },
            },
            plant=dict(base["plant"], rate_time_constant_s=float(rng.uniform(0.01, 0.05))),
            duration_s=16.0,
        )
        worlds.append(SitlConfig.model_validate(spec))
    return worlds


def _worker(start: int, count: int, total: int, seed: int) -> None:
    """One engine process: flights [start, start + count) of the drawn set; prints a JSON line."""
    import resource

    from gameflight.config.mission import load_mission
    from gameflight.planner import plan
    from gameflight.sim.batch import simulate_batch
    from gameflight.sim.kernel import warm_up

    t_import = time.perf_counter()
    warm_up()
    t_loaded = time.perf_counter()
    m = load_mission(MISSION)
    s = plan(m)
    worlds = draw_worlds(m, total, seed)[start : start + count]
    t0 = time.perf_counter()
    summaries = simulate_batch(m, s, worlds, keep_series=False)
    wall = time.perf_counter() - t0
    errs = [x.max_error_m for x in summaries if x.max_error_m is not None]
    print(
        json.dumps(
            {
                "flights": len(summaries),
                "wall_s": wall,
                "kernel_load_s": t_loaded - t_import,
                "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
                "p50_max_error_m": float(np.median(errs)),
                "p95_max_error_m": float(np.percentile(errs, 95)),
            }
        )
    )


def _spawn(start: int, count: int, total: int, seed: int) -> subprocess.Popen:
    cmd = [sys.executable, __file__, "--worker", str(start), str(count), "--flights", str(total), "--seed", str(seed)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=1000)
    ap.add_argument("--reference", type=int, default=20, help="flights flown on the per-flight path (scaled)")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--worker", nargs=2, type=int, metavar=("START", "COUNT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        _worker(args.worker[0], args.worker[1], args.flights, args.seed)
        return
    n, sim_s = args.flights, 16.0
    one = json.loads(_spawn(0, n, n, args.seed).communicate()[0])
    print(
        f"engine, 1 process: {n} flights of {sim_s:.0f} s in {one['wall_s']:.1f} s "
        f"-> {n * sim_s / one['wall_s']:.0f}x real time on one core (target >= 270x per core); "
        f"peak RSS {one['peak_rss_mib']:.0f} MiB (target < 1024 MiB); kernel cached load {one['kernel_load_s']:.2f} s; "
        f"max error [6, 14] s P50 {one['p50_max_error_m'] * 100:.2f} cm, P95 {one['p95_max_error_m'] * 100:.2f} cm"
    )
    half = n // 2
    t0 = time.perf_counter()
    procs = [_spawn(0, half, n, args.seed), _spawn(half, n - half, n, args.seed)]
    outs = [json.loads(p.communicate()[0]) for p in procs]
    wall2 = time.perf_counter() - t0
    print(
        f"engine, 2 processes: {n} flights in {wall2:.1f} s wall from start to end (target < 60 s), "
        f"batches {outs[0]['wall_s']:.1f} s and {outs[1]['wall_s']:.1f} s "
        f"-> {n * sim_s / wall2 / 2:.0f}x real time per core"
    )

    from gameflight.config.mission import load_mission
    from gameflight.planner import plan
    from gameflight.sim.batch import simulate_batch
    from gameflight.sim.reference import simulate_reference
    from gameflight.sim.world import make_controller, sitl_disturbance_observer

    m = load_mission(MISSION)
    s = plan(m)
    worlds = draw_worlds(m, n, args.seed)
    idx = np.linspace(0, n - 1, min(args.reference, n)).round().astype(int)
    subset = [worlds[i] for i in idx]
    t0 = time.perf_counter()
    # the game as the engine flies it in each world: with its own disturbance observer (a truth section: on)
    refs = [
        simulate_reference(
            m, s, make_controller("game", s, m, disturbance_observer=sitl_disturbance_observer(m, w)), sitl=w
        )
        for w in subset
    ]
    per_flight = (time.perf_counter() - t0) / len(subset)
    engine = simulate_batch(m, s, subset)
    dx = max(float(np.max(np.abs(e.x - r.x))) for e, r in zip(engine, refs))
    engine_per_flight = one["wall_s"] / n
    print(
        f"per-flight path: {len(subset)} of the flights in {per_flight * len(subset):.1f} s, "
        f"{per_flight * 1e3:.0f} ms per flight ({sim_s / per_flight:.0f}x real time) -> {per_flight * n:.0f} s for "
        f"{n} on one core; engine {engine_per_flight * 1e3:.1f} ms per flight: {per_flight / engine_per_flight:.1f}x "
        f"faster (target >= 5x); largest state difference engine - per-flight on those flights {dx:.1e}"
    )


if __name__ == "__main__":
    main()
