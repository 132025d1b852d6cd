"""Entry-planning benchmark (issue 19 item 3): the time ``fly`` takes at the switch to plan its entry.

Since issue 19 the mission's own schedule (and its P(0)) is planned before the flight
(:func:`gameflight.planner.plan_mission`); at the switch :func:`gameflight.planner.plan_entry` finds the
entry's durations, solves only the entry segment of the game backward from the mission's P(0) (compiled
RK4 steps) and joins the two schedules. This times that call over 20 starts per mission: 10 ground
take-offs and 10 joins from a hover, from different positions (seeded), with the solver compiled
beforehand (as ``fly`` does in its set-up). Beside it, for the same mission and one start of each kind,
the whole-horizon solve ``fly`` ran at the switch before (the entry reference planned with
``plan_reference`` over entry and mission), timed in the same run.

Printed: p50 / p99 / max (ms) per mission and start kind, with the load average before and after.
Wall-clock figures are noisy on a shared machine: compare the two columns of one run.

Run:  python benchmarks/bench_entry.py [--missions viviani helix ...] [--starts 20]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gameflight.config.fly import EntryConfig  # noqa: E402
from gameflight.config.mission import load_mission  # noqa: E402
from gameflight.planner import (  # noqa: E402
    _mission_plan_args,
    plan_entry,
    plan_mission,
    plan_reference,
    warm_entry_solver,
)


def starts(mission, count: int, rng: np.random.Generator):
    """``count`` starts: half on the ground (z = 0, at rest), half hovering (z 0.6-1.6 m, up to 0.2 m/s), all
    within 2.5 m (horizontally) of the reference's start."""
    p_ref0 = mission.build_reference().sample(np.array([0.0])).pos[0]
    out = []
    for i in range(count):
        xy = p_ref0[:2] + rng.uniform(-1.5, 1.5, size=2)
        if i % 2 == 0:
            out.append(("takeoff", np.array([xy[0], xy[1], 0.0]), np.zeros(3)))
        else:
            v = rng.uniform(-0.2, 0.2, size=3)
            out.append(("join", np.array([xy[0], xy[1], rng.uniform(0.6, 1.6)]), v))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", nargs="+", default=["viviani", "helix", "figure_eight", "viviani_px4"])
    ap.add_argument("--starts", type=int, default=20)
    args = ap.parse_args()
    load0 = os.getloadavg()
    print(f"load average before: {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} ({os.cpu_count()} cores)")
    t = time.perf_counter()
    warm_entry_solver()
    print(f"entry solver compiled or loaded from numba's cache in {time.perf_counter() - t:.2f} s (fly's set-up)")
    cfg = EntryConfig(max_distance_m=20.0)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(19)
    print(
        f"{'mission':14s} {'kind':8s} {'n':>3s} {'p50 ms':>8s} {'p99 ms':>8s} {'max ms':>8s} {'entry s':>8s}"
        f" {'whole-horizon ms (before)':>26s}"
    )
    all_ms = []
    for name in args.missions:
        mission = load_mission(ROOT / "missions" / f"{name}.yaml")
        mp = plan_mission(mission)  # before the flight
        by_kind: dict[str, list] = {}
        for kind, p, v in starts(mission, args.starts, rng):
            t = time.perf_counter()
            ep = plan_entry(mission, p, v, q, cfg, mission_plan=mp)
            by_kind.setdefault(kind, []).append((time.perf_counter() - t, ep))
        for kind, rows in by_kind.items():
            ms = np.array([1e3 * r[0] for r in rows])
            all_ms.extend(ms)
            ep = rows[0][1]
            t = time.perf_counter()
            plan_reference(ep.reference, horizon_s=ep.reference.duration, **_mission_plan_args(mission))
            before = 1e3 * (time.perf_counter() - t)
            lengths = np.array([r[1].entry_s for r in rows])
            print(
                f"{name:14s} {kind:8s} {len(ms):3d} {np.percentile(ms, 50):8.1f} {np.percentile(ms, 99):8.1f} "
                f"{ms.max():8.1f} {lengths.min():3.1f}-{lengths.max():3.1f} {before:26.0f}"
            )
    a = np.array(all_ms)
    load1 = os.getloadavg()
    print(
        f"all {len(a)} starts: p50 {np.percentile(a, 50):.1f} ms, p99 {np.percentile(a, 99):.1f} ms, "
        f"max {a.max():.1f} ms"
    )
    print(f"load average after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")


if __name__ == "__main__":
    main()
