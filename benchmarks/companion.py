"""fly on a busy companion computer (issue 19): viviani from the ground with real processes, idle and under load.

Each case is the real ``gameflight sitl MISSION --mavlink udpout:127.0.0.1:P`` (the simulated PX4 vehicle, on the
ground at the origin) and ``gameflight fly MISSION --connection udpin:127.0.0.1:P --arm`` (its planned take-off and
entry, the mission, the calm end), over loopback, with the mission's shipped ``fly:`` section (pose timeout and
stall check 0.1 s: the failsafes a user flies with), the cases:

- ``idle``: nothing beside them (the machine's other work aside);
- ``cpu2``: ``stress-ng --cpu 2`` beside them (a camera pipeline, a VIO: every core busy);
- ``core``: fly's loop pinned to one core (``fly.cpu: [CORE]``, the last core this process may use) that a
  ``stress-ng --cpu 1 --taskset CORE`` hog shares (a companion computer's budget: one core for flight).

The simulated vehicle stands for the autopilot, which is another computer: it runs at SCHED_FIFO 20 where allowed
(``chrt``; on a loaded machine at normal priority its telemetry stalled > 100 ms and fly rightly ended in ``pose
timeout``), and in the ``core`` case on the other cores.

fly runs under a garbage-collector probe (``gc.callbacks``, this script's ``PROBE``): the collections that ran
while automatic collection was off (fly's loop; issue 19 saw generation-2 ones of 52-143 ms) are counted from
outside fly's own bookkeeping. Printed per case: the loop's period p50/p99 and period-error p99, pose -> setpoint
p50/p99, overruns, stalls, pose timeouts, the time below rate, the entry's planning time, the tracking max / RMS
over the mission's window (``sitl.metrics.window_s``, from the entry's end), the end and exit code, the
scheduling fly got, and the 1-minute load average (at the start, and the mean and max sampled every second while
fly ran). The machine may be shared: quote the load average with every figure.

Run:  .venv/bin/python benchmarks/companion.py [--cases idle,cpu2,core] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from gameflight.config.mission import load_mission  # noqa: E402
from gameflight.sim.log import read_log  # noqa: E402
from support.procs import GAMEFLIGHT, free_udp_port, stop  # noqa: E402

MISSION = ROOT / "missions" / "viviani.yaml"
CASES = ("idle", "cpu2", "core")

#: fly under a garbage-collector probe: every collection's generation, duration and whether automatic collection
#: was on (off: inside fly's loop), written as JSON to $COMPANION_GC_LOG at exit
PROBE = """
import atexit, gc, json, os, runpy, sys, time
_rec, _start = [], {}
def _probe(phase, info):
    if phase == "start":
        _start["t"], _start["on"] = time.perf_counter(), gc.isenabled()
    else:
        _rec.append((info["generation"], time.perf_counter() - _start["t"], _start["on"]))
gc.callbacks.append(_probe)
atexit.register(lambda: json.dump(_rec, open(os.environ["COMPANION_GC_LOG"], "w")))
sys.argv = ["gameflight"] + sys.argv[1:]
runpy.run_module("gameflight.cli", run_name="__main__", alter_sys=True)
"""


def mission_copy(folder: Path, **fly) -> Path:
    """viviani.yaml with an absolute vehicle path (and ``fly`` keys added): a file fly can read from anywhere."""
    import yaml

    doc = yaml.safe_load(MISSION.read_text())
    doc["vehicle"] = str((MISSION.parent / doc["vehicle"]).resolve())
    if fly:
        doc["fly"] = {**(doc.get("fly") or {}), **fly}
    path = folder / "viviani.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


class LoadSampler:
    """The 1-minute load average, every second, in a thread."""

    def __init__(self):
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.wait(1.0):
            self.samples.append(os.getloadavg()[0])

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=2)


def hog_for(case: str, core: int, seconds: float) -> list[str] | None:
    if case == "cpu2":
        return ["stress-ng", "--cpu", "2", "--timeout", f"{int(seconds)}s", "--quiet"]
    if case == "core":
        return ["stress-ng", "--cpu", "1", "--taskset", str(core), "--timeout", f"{int(seconds)}s", "--quiet"]
    return None


def vehicle_prefix(case: str, core: int) -> list[str]:
    """The simulated vehicle stands for the autopilot, another computer: it must not starve with fly's. At
    SCHED_FIFO 20 where allowed (``chrt``), and in the ``core`` case off fly's core (``taskset``)."""
    prefix = []
    if shutil.which("chrt") and os.geteuid() == 0:
        prefix += ["chrt", "-f", "20"]
    others = sorted(os.sched_getaffinity(0) - {core})
    if case == "core" and others and shutil.which("taskset"):
        prefix += ["taskset", "-c", ",".join(map(str, others))]
    return prefix


def window_errors(log_dir: Path, summary: dict) -> tuple[float, float]:
    """Max and RMS (m) of the position error over the mission's window (``sitl.metrics.window_s``; its end null:
    2 s before the reference's end), against the reference's closed form, not the logged X* (which the
    disturbance observer shifts): the pose logged at schedule time t was sampled ``pose_age_s`` earlier, and with a
    planned entry the mission's time 0 is ``entry_s`` after the switch."""
    mission = load_mission(MISSION)
    ref = mission.build_reference()
    start, end = mission.sitl.metrics.window_s
    if end is None:
        end = float(ref.duration) - 2.0
    shift = float((summary.get("entry") or {}).get("entry_s") or 0.0)
    log = read_log(log_dir / "flight.csv")
    t_mission = log["t"] - log["pose_age_s"] - shift
    w = (t_mission >= start) & (t_mission <= end)
    if not w.any():
        return float("nan"), float("nan")
    e = np.linalg.norm(log.stack("x", "y", "z")[w] - ref.path.derivatives(t_mission[w])[0], axis=1)
    return float(e.max()), float(np.sqrt(np.mean(e**2)))


def run_case(case: str, folder: Path, core: int) -> dict:
    folder.mkdir(parents=True, exist_ok=True)
    mission = mission_copy(folder, **({"cpu": [core]} if case == "core" else {}))
    port = free_udp_port()
    log_dir = folder / "log"
    gc_log = folder / "gc.json"
    load_start = os.getloadavg()[0]
    hog = vehicle = fly = None
    t0 = time.monotonic()
    try:
        cmd = hog_for(case, core, 150)
        if cmd is not None:
            hog = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            time.sleep(2.0)  # the hog at work before fly starts
        vehicle = subprocess.Popen(
            vehicle_prefix(case, core)
            + GAMEFLIGHT
            + ["sitl", str(mission), "--mavlink", f"udpout:127.0.0.1:{port}", "--duration", "150"],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.STDOUT,
        )
        with LoadSampler() as load:
            fly = subprocess.Popen(
                [sys.executable, "-c", PROBE, "fly", str(mission), "--connection", f"udpin:127.0.0.1:{port}", "--arm"]
                + ["--no-dashboard", "--log-dir", str(log_dir)],
                cwd=ROOT,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                env={**os.environ, "COMPANION_GC_LOG": str(gc_log)},
            )
            out, _ = fly.communicate(timeout=240)
    finally:
        stop(fly, vehicle, hog)
    row: dict = {"case": case, "exit": fly.returncode, "wall_s": time.monotonic() - t0, "load_start": load_start}
    row["load_mean"] = float(np.mean(load.samples)) if load.samples else load_start
    row["load_max"] = float(np.max(load.samples)) if load.samples else load_start
    row["output"] = out
    summary_path = log_dir / "summary.json"
    if not summary_path.exists():
        return row
    s = json.loads(summary_path.read_text())
    loop = s["loop"]
    row.update(
        reason=s["reason"],
        detail=s["detail"],
        scheduling=(loop.get("scheduling") or {}).get("text"),
        **{
            k: loop.get(k)
            for k in (
                "ticks",
                "overruns",
                "overruns_in_flight",
                "stalls",
                "period_p50_ms",
                "period_p99_ms",
                "period_err_p99_ms",
                "latency_p50_ms",
                "latency_p99_ms",
                "compute_p50_ms",
                "compute_p99_ms",
                "below_rate_s",
                "below_rate_episodes",
                "lowest_rate_hz",
            )
        },
    )
    row["pose_timeouts"] = int(s["reason"] == "pose_timeout")
    entry = s.get("entry") or {}
    row["entry_plan_ms"] = 1e3 * entry["plan_time_s"] if "plan_time_s" in entry else None
    row["entry_s"] = entry.get("entry_s")
    if (log_dir / "flight.csv").exists():
        row["track_max_cm"], row["track_rms_cm"] = (100 * x for x in window_errors(log_dir, s))
    if gc_log.exists():
        rec = json.loads(gc_log.read_text())
        in_loop = [(g, d) for g, d, on in rec if not on]
        row["gc_in_loop"] = {f"gen{g}": sum(1 for x, _ in in_loop if x == g) for g in (0, 1, 2)}
        row["gc_in_loop_max_ms"] = 1e3 * max((d for _, d in in_loop), default=0.0)
        row["gc_outside_gen2_max_ms"] = 1e3 * max((d for g, d, on in rec if on and g == 2), default=0.0)
    return row


def _f(x, fmt: str) -> str:
    return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, fmt)


def line(r: dict) -> str:
    if "reason" not in r:
        return f"{r['case']}: fly exit {r['exit']}, no summary; its output:\n{r['output']}"
    gc_txt = ""
    if "gc_in_loop" in r:
        g = r["gc_in_loop"]
        gc_txt = f" | gc in loop gen0/1/2 {g['gen0']}/{g['gen1']}/{g['gen2']} (max {r['gc_in_loop_max_ms']:.2f} ms)"
    return (
        f"{r['case']:5s} | exit {r['exit']} {r['reason']} | {r['scheduling']} | load {r['load_start']:.1f} -> mean "
        f"{r['load_mean']:.1f} max {r['load_max']:.1f}\n"
        f"      period p50 {_f(r['period_p50_ms'], '.2f')} p99 {_f(r['period_p99_ms'], '.2f')} ms, error p99 "
        f"{_f(r['period_err_p99_ms'], '.3f')} ms | pose->setpoint p50 {_f(r['latency_p50_ms'], '.3f')} p99 "
        f"{_f(r['latency_p99_ms'], '.3f')} ms | compute p50 {_f(r['compute_p50_ms'], '.3f')} p99 "
        f"{_f(r['compute_p99_ms'], '.3f')} ms\n"
        f"      {r['ticks']} setpoints, {r['overruns']} overruns ({r['overruns_in_flight']} in flight), "
        f"{r['stalls']} stalls, {r['pose_timeouts']} pose "
        f"timeouts, below rate {_f(r['below_rate_s'], '.2f')} s ({r['below_rate_episodes']} episodes) | entry "
        f"{_f(r['entry_s'], '.2f')} s planned in {_f(r['entry_plan_ms'], '.0f')} ms | tracking max "
        f"{_f(r.get('track_max_cm'), '.2f')} cm RMS {_f(r.get('track_rms_cm'), '.2f')} cm{gc_txt}"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of {', '.join(CASES)}")
    ap.add_argument("--out", type=Path, help="keep the flights' folders here (default: a temporary folder)")
    ap.add_argument("--json", action="store_true", help="also print every figure as JSON")
    args = ap.parse_args(argv)
    cases = args.cases.split(",")
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        ap.error(f"unknown case {unknown[0]!r}: use {', '.join(CASES)}")
    if any(c != "idle" for c in cases) and shutil.which("stress-ng") is None:
        ap.error("the cpu2 and core cases need stress-ng (Debian: apt-get install stress-ng)")
    core = max(os.sched_getaffinity(0))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        base = args.out or Path(tmp)
        for case in cases:
            rows.append(run_case(case, base / case, core))
            print(line(rows[-1]), flush=True)
    if args.json:
        print(json.dumps([{k: v for k, v in r.items() if k != "output"} for r in rows], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
