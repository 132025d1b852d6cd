"""Issue 10's acceptance figures: ground to ground, the far start, sitl with a rate lag.

1. ``fly`` (its own assembly, services.fly.fly_over) of every shipped mission against the simulated PX4
   (``sitl --mavlink``'s protocol object), in lockstep on a simulated clock (tests/support/lockstep.py),
   the vehicle starting on the ground at the origin, ``--entry plan``: the end reason, the entry and its
   planning time, the max error, and where the vehicle is at the end of the calm end (true state);
   then with a 40 ms plant rate lag for the low-alpha missions (and the Viviani curve).
2. The far start (hover at (30, 0, 1.5) m, vehicle at the origin): with ``--entry plan`` refused before
   arming (exit 2), with ``--entry none`` ended in Hold (exit 4).
3. In-process ``sitl`` from the mission start with a 33 ms rate lag on the figure-eight and the experiment
   mission, ``--entry none`` and ``--entry plan``: the max error over the whole flight.
4. The calm end: ``fly`` of every shipped mission from the mission's own start (lockstep, ``--entry none``),
   the end reason and where the vehicle is at the end of the final hold (true state).

The suite flies a few of these (tests/test_entry.py: two missions' entries with 4 s of their course;
tests/test_calm_end.py: viviani_drag and viviani_px4 whole); every mission, whole, is this benchmark's.
Its output is quoted in docs/testing.md.

Run:  python benchmarks/ground_to_ground.py [--quick] [--sections 1 4]
      (--quick: only viviani and figure_eight in 1. and 4.; --sections: only these sections)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from gameflight.config.mission import load_mission  # noqa: E402
from gameflight.planner import plan  # noqa: E402
from gameflight.services.fly import FlyResult, flight_config  # noqa: E402
from gameflight.services.sitl import fly_sitl  # noqa: E402
from support.lockstep import Lockstep  # noqa: E402

FAR = """version: 1
name: far_hover
reference: {{kind: hover, position: [30.0, 0.0, 1.5], duration_s: 12.0}}
game: {{alpha: 0.01}}
vehicle: {vehicle}
"""


def fly_lockstep(mission, entry: str):
    schedule = plan(mission)
    cfg = flight_config(mission, entry=entry)
    with Lockstep(mission, schedule, cfg) as ls:
        run = ls.fly(arm=True, entry=entry)
    return run, schedule, cfg


def exit_code(result) -> int:
    err = FlyResult(None, result, {}).failsafe_error()
    return 0 if err is None else err.exit_code


def ground_row(path: Path, lag: float | None) -> str:
    mission = load_mission(path).with_sitl_start((0.0, 0.0, 0.0), lag)
    run, schedule, cfg = fly_lockstep(mission, "plan")
    r = run.result
    if r.entry is None or r.reason.key != "completed":
        lag_txt = "own" if lag is None else f"{1e3 * lag:.0f} ms"
        return f"{path.stem:<20} {lag_txt:>6}  exit {exit_code(r)}: {r.reason.key}: {r.detail}"
    t_end = run.t0 + r.horizon_s + cfg.hold_s
    i = min(int(np.searchsorted(run.truth_t, t_end)), len(run.truth_t) - 1)
    p_end = run.truth_p[i]
    v = (run.truth_p[i] - run.truth_p[i - 20]) / (run.truth_t[i] - run.truth_t[i - 20])
    err = float(np.linalg.norm(p_end - schedule.x_nom[-1, 0:3]))
    e = r.entry
    return (
        f"{path.stem:<20} {'own' if lag is None else f'{1e3 * lag:.0f} ms':>6}  exit {exit_code(r)} {r.reason.key:<10}"
        f" {e['kind']} {e['entry_s']:5.2f} s plan {1e3 * e['plan_time_s']:5.0f} ms"
        f"  max err {100 * r.max_error_m:6.2f} cm  end {100 * err:5.2f} cm  {100 * np.linalg.norm(v):5.2f} cm/s"
        f"  sat {r.saturation['saturated']}/{r.saturation['setpoints']}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--sections", type=int, nargs="+", choices=(1, 2, 3, 4), default=[1, 2, 3, 4])
    args = ap.parse_args()
    missions = sorted((ROOT / "missions").glob("*.yaml"))
    if args.quick:
        missions = [p for p in missions if p.stem in ("viviani", "figure_eight")]
    if 1 in args.sections:
        ground_section(missions)
    if 2 in args.sections:
        far_section()
    if 3 in args.sections:
        lag_section()
    if 4 in args.sections:
        calm_end_section(missions)


def ground_section(missions) -> None:
    print("1. fly --entry plan from the ground at the origin, lockstep against the simulated PX4")
    print("   (rate lag: the mission's own, then 40 ms)")
    for path in missions:
        print(ground_row(path, None), flush=True)
    for name in ("viviani_experiment", "figure_eight", "viviani"):
        print(ground_row(ROOT / "missions" / f"{name}.yaml", 0.04), flush=True)


def far_section() -> None:
    print("\n2. far start: hover at (30, 0, 1.5) m, the vehicle on the ground at the origin")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "far.yaml"
        path.write_text(FAR.format(vehicle=ROOT / "configs" / "vehicles" / "quad_690g.yaml"))
        far = load_mission(path)
        for entry in ("plan", "none"):
            run, _, _ = fly_lockstep(far, entry)
            r = run.result
            armed = any(text == "armed" for _, text in run.vehicle_events)
            print(
                f"--entry {entry:<5} exit {exit_code(r)}  {r.reason.key}: {r.detail}  "
                f"(armed: {armed}; flown {r.duration_s:.2f} s, hand-over {r.handover_mode})"
            )


def lag_section() -> None:
    print("\n3. sitl from the mission start, 33 ms rate lag")
    for name in ("figure_eight", "viviani_experiment"):
        for entry in ("none", "plan"):
            s = fly_sitl(ROOT / "missions" / f"{name}.yaml", rate_lag=0.033, entry=entry).summary
            print(
                f"{name:<20} --entry {entry:<5} max error (whole flight) {100 * s['max_error_whole_flight_m']:7.2f} cm,"
                f" window RMS {100 * s['rms_error_m']:.2f} cm, final {100 * s['final_error_m']:.2f} cm, "
                f"saturated {s['saturation_time_s']:.2f} s"
            )


def calm_end_section(missions) -> None:
    print("\n4. calm end: fly from each mission's own start, lockstep (--entry none)")
    for path in missions:
        mission = load_mission(path)
        schedule = plan(mission)
        cfg = flight_config(mission)
        with Lockstep(mission, schedule, cfg) as ls:
            run = ls.fly(arm=True)
        r = run.result
        t_end = run.t0 + schedule.horizon + cfg.hold_s
        i = min(int(np.searchsorted(run.truth_t, t_end)), len(run.truth_t) - 1)
        v = (run.truth_p[i] - run.truth_p[i - 20]) / (run.truth_t[i] - run.truth_t[i - 20])
        err = float(np.linalg.norm(run.truth_p[i] - schedule.x_nom[-1, 0:3]))
        print(
            f"{path.stem:<20} exit {exit_code(r)} {r.reason.key:<10} end {100 * err:5.2f} cm from the end point,"
            f" {100 * np.linalg.norm(v):5.2f} cm/s",
            flush=True,
        )


if __name__ == "__main__":
    main()
