"""Issue 9's acceptance conditions, measured: a vehicle that is not the model.

A: true hover throttle 0.5, vehicle file 0.35, MPC_THR_HOVER reporting 0.42, the hover throttle rising
   0.004 per second after arming, a 40 ms rate-loop lag (the sitl sections of missions/viviani_thrust.yaml);
B: A plus rotor drag D = diag(0.5, 0.5, 0.2) 1/s on the air-relative velocity and a 1.2 m/s wind;
C: the same in the in-process sitl, and missions/viviani_rotorpy.yaml (RotorPy, aerodynamics on, 3 m/s wind).

The mission is missions/viviani.yaml as shipped (the paper's game) with those sitl sections, flown with:
``defaults`` (fly's defaults: the hover-throttle estimate and the disturbance observer), ``no observer``
(``fly.disturbance_observer.enabled: false``: what main flew before the observer) and ``+integral+lag``
(``game.integral`` and ``game.rate_lag`` on top of the defaults). The wire runs are real
``gameflight sitl --mavlink`` and ``gameflight fly --arm`` processes on loopback; the figure is the max
position error over [6, 14] s after the offboard switch from fly's CSV, the exit code, and the distance and
speed 3 s after t_f (``--hold-s 3``). The last lines are the verdicts of A, B and C with the defaults.
Wire figures move with the machine's load (a stalled fly process flies a worse curve).

    python benchmarks/nature_acceptance.py            # everything (about 4 minutes)
    python benchmarks/nature_acceptance.py --no-wire  # the in-process sitl only
    python benchmarks/nature_acceptance.py --entry plan  # fly's default entry on the wire (see --help)
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gameflight.sim.log import read_log  # noqa: E402

GAMEFLIGHT = [sys.executable, "-m", "gameflight.cli"]
BASE = ROOT / "missions" / "viviani.yaml"
NATURE = ROOT / "missions" / "viviani_thrust.yaml"  #: its sitl.plant and sitl.vehicle_truth are condition A
ROTORPY = ROOT / "missions" / "viviani_rotorpy.yaml"
DRAG_WIND = {"drag": {"d_per_s": [0.5, 0.5, 0.2]}, "wind": {"velocity_m_s": [1.2, 0.0, 0.0]}}
#: variant -> (game keys, fly keys)
VARIANTS = {
    "defaults": ({}, {}),
    "no observer": ({}, {"disturbance_observer": {"enabled": False}}),
    "+integral+lag": ({"integral": {"weight": 1.0, "limit_m_s": 2.0}, "rate_lag": True}, {}),
}
BOUNDS_CM = {"A": 1.5, "B": 3.0, "C": 5.0}  #: issue 9's acceptance bounds over [6, 14] s
REST_CM = 5.0  #: A: within this of the final point 3 s after t_f


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_")


def mission_file(folder: Path, condition: str, variant: str, base: Path = BASE) -> Path:
    """missions/viviani.yaml with condition A's sitl sections (B: and the drag and wind), the variant's keys."""
    m = yaml.safe_load(base.read_text())
    m["name"] = f"nature_{condition}_{_slug(variant)}"
    m["vehicle"] = str(ROOT / "configs" / "vehicles" / "quad_690g.yaml")
    game, fly = VARIANTS[variant]
    m["game"].update(game)
    m.setdefault("fly", {}).update(fly)
    if base == BASE:
        nature = yaml.safe_load(NATURE.read_text())["sitl"]
        m["sitl"]["plant"] = nature["plant"]
        m["sitl"]["vehicle_truth"] = nature["vehicle_truth"]
    if condition == "B":
        m["sitl"]["disturbance"] = DRAG_WIND
    path = folder / f"{m['name']}.yaml"
    path.write_text(yaml.safe_dump(m, sort_keys=False))
    return path


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def in_process(path: Path) -> float:
    out = subprocess.run(
        GAMEFLIGHT + ["sitl", str(path), "--json", "--window", "6", "14"], capture_output=True, text=True
    )
    return float(json.loads(out.stdout)["max_error_m"]) if out.returncode == 0 else float("nan")


def on_the_wire(path: Path, folder: Path, entry: str = "none") -> dict:
    port = free_port()
    vehicle = subprocess.Popen(
        GAMEFLIGHT + ["sitl", str(path), "--mavlink", f"udpout:127.0.0.1:{port}", "--duration", "45"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
    )
    logs = folder / f"{path.stem}-fly"
    try:
        fly = subprocess.run(
            GAMEFLIGHT
            + ["fly", str(path), "--connection", f"udpin:127.0.0.1:{port}", "--arm", "--no-dashboard", "--hold-s", "3"]
            + ["--log-dir", str(logs), "--entry", entry],
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        vehicle.kill()
        vehicle.wait()
    row = {"exit": fly.returncode}
    csv = logs / "flight.csv"
    if csv.exists():
        log = read_log(csv)
        t, e = log["t"], np.linalg.norm(log.stack("x", "y", "z") - log.stack("x_ref", "y_ref", "z_ref"), axis=1)
        # with a planned entry the schedule's time 0 is the switch and the mission starts entry_s later: score
        # the mission's [6, 14] s
        shift = 0.0
        summary = logs / "summary.json"
        if summary.exists():
            shift = float((json.loads(summary.read_text()).get("entry") or {}).get("entry_s") or 0.0)
        row["entry_s"] = shift
        w = (t >= 6.0 + shift) & (t <= 14.0 + shift)
        row["max_6_14_cm"] = 100 * float(e[w].max()) if w.any() else float("nan")
        row["end_cm"] = 100 * float(e[-1])
        row["end_speed_cm_s"] = 100 * float(np.linalg.norm(log.stack("vx", "vy", "vz")[-1]))
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-wire", action="store_true", help="only the in-process sitl")
    ap.add_argument(
        "--entry",
        choices=("none", "plan"),
        default="none",
        help="fly's entry on the wire: none (default: issue 9's conditions are measured from the switch with the "
        "paper's step start, 2.5 m from X*(0)) or plan (fly's default: a take-off from the ground first, scored "
        "over the mission's [6, 14] s, entry_s after the switch)",
    )
    args = ap.parse_args()
    verdict = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        print("| condition | flown with | sitl max [6, 14] s | wire max [6, 14] s | wire exit | 3 s after t_f |")
        print("|---|---|---|---|---|---|")
        for condition in ("A", "B"):
            for variant in VARIANTS:
                path = mission_file(folder, condition, variant)
                sitl_cm = 100 * in_process(path)
                wire = {} if args.no_wire else on_the_wire(path, folder, args.entry)
                wire_cm = f"{wire['max_6_14_cm']:.2f} cm" if "max_6_14_cm" in wire else "-"
                rest = f"{wire['end_cm']:.2f} cm, {wire['end_speed_cm_s']:.2f} cm/s" if "end_cm" in wire else "-"
                print(
                    f"| {condition} | {variant} | {sitl_cm:.2f} cm | {wire_cm} | {wire.get('exit', '-')} | {rest} |",
                    flush=True,
                )
                if variant == "defaults":
                    verdict[condition] = (sitl_cm, wire)
        for variant in VARIANTS:
            rotorpy_cm = 100 * in_process(mission_file(folder, "C", variant, base=ROTORPY))
            print(f"| C (RotorPy, 3 m/s wind) | {variant} | {rotorpy_cm:.2f} cm | - | - | - |", flush=True)
            if variant == "defaults":
                verdict["RotorPy"] = rotorpy_cm
    print()
    for condition in ("A", "B"):
        sitl_cm, wire = verdict[condition]
        bound = BOUNDS_CM[condition]
        if wire:
            ok = wire.get("max_6_14_cm", math.inf) < bound and wire["exit"] == 0
            if condition == "A":
                ok = ok and wire.get("end_cm", math.inf) < REST_CM
            rest = f", {wire['end_cm']:.2f} cm from the end point 3 s after t_f" if "end_cm" in wire else ""
            line = f"wire {wire.get('max_6_14_cm', math.nan):.2f} cm (< {bound:g}), exit {wire['exit']}{rest}"
            print(f"{condition}: {'met' if ok else 'NOT met'}: {line}")
    a_cm, b_cm, r_cm = verdict["A"][0], verdict["B"][0], verdict["RotorPy"]
    c_ok = a_cm < BOUNDS_CM["A"] and b_cm < BOUNDS_CM["B"] and r_cm < BOUNDS_CM["C"]
    print(
        f"C: {'met' if c_ok else 'NOT met'}: sitl A {a_cm:.2f} cm (< 1.5), B {b_cm:.2f} cm (< 3), "
        f"RotorPy {r_cm:.2f} cm (< 5)"
    )


if __name__ == "__main__":
    main()
