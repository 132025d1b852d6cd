"""Issue 18's acceptance, measured: the suite on fresh clones, idle and with ``stress-ng --cpu 2`` beside it.

Each run is exactly the issue's command, on a clone of the current commit in a new temporary folder (so no numba
cache, no venv, nothing left from another run)::

    d=$(mktemp -d) && git clone -q . "$d" && (cd "$d" && CI=true bash .ci/run)

With ``--stress`` a ``stress-ng --cpu 2`` (Debian's package) runs for the whole run and is stopped after it.
Prints one row per run (pytest's own "N passed in S s", the compile line, the whole run's wall time, the load
average at its end) and a Markdown table at the end; ``--json`` for the rows as JSON.

    python benchmarks/suite_runs.py --idle 3 --stress 3

The runs take 6-20 minutes each on the 2-core machine: nothing else should run beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def one_run(stress: bool, keep_log: Path | None) -> dict:
    folder = Path(tempfile.mkdtemp(prefix="gameflight-suite-"))
    hog = None
    try:
        subprocess.run(["git", "clone", "-q", str(ROOT), str(folder / "repo")], check=True)
        commit = subprocess.run(
            ["git", "-C", str(folder / "repo"), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
        ).stdout.strip()
        if stress:
            if shutil.which("stress-ng") is None:
                sys.exit("stress-ng is not installed (Debian: apt-get install stress-ng)")
            hog = subprocess.Popen(
                ["stress-ng", "--cpu", "2", "--quiet"],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
            time.sleep(2.0)
        t0 = time.monotonic()
        res = subprocess.run(
            ["bash", ".ci/run"],
            cwd=folder / "repo",
            env=dict(os.environ, CI="true"),
            capture_output=True,
            text=True,
        )
        wall = time.monotonic() - t0
        load = os.getloadavg()
    finally:
        if hog is not None:
            os.killpg(hog.pid, signal.SIGTERM)
            hog.wait(timeout=30)
    out = res.stdout + res.stderr
    if keep_log is not None:
        keep_log.write_text(out)
    summary = re.findall(r"=+ (.*? in [0-9.]+s.*?) =+", out)
    passed = re.search(r"(\d+) passed", summary[-1]) if summary else None
    secs = re.search(r" in ([0-9.]+)s", summary[-1]) if summary else None
    compile_s = re.search(r"SITL engine ready in ([0-9.]+) s", out)
    shutil.rmtree(folder, ignore_errors=True)
    return {
        "mode": "stress-ng --cpu 2" if stress else "idle",
        "commit": commit,
        "exit": res.returncode,
        "pytest": summary[-1] if summary else "(no summary line)",
        "passed": int(passed.group(1)) if passed else 0,
        "pytest_s": float(secs.group(1)) if secs else None,
        "compile_s": float(compile_s.group(1)) if compile_s else None,
        "wall_s": round(wall, 1),
        "load_1min": round(load[0], 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--idle", type=int, default=3, help="runs on the idle machine")
    ap.add_argument("--stress", type=int, default=3, help="runs with stress-ng --cpu 2 beside them")
    ap.add_argument("--logs", type=Path, default=None, help="keep each run's output in this folder")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    plan = [False] * args.idle + [True] * args.stress
    for i, stress in enumerate(plan):
        log = None
        if args.logs is not None:
            args.logs.mkdir(parents=True, exist_ok=True)
            log = args.logs / f"run{i + 1}-{'stress' if stress else 'idle'}.log"
        row = one_run(stress, log)
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print("\n| run | mode | commit | exit | pytest | compile (s) | whole run (s) | load at end |")
    print("|---|---|---|---|---|---|---|---|")
    for i, r in enumerate(rows, 1):
        print(
            f"| {i} | {r['mode']} | {r['commit']} | {r['exit']} | {r['pytest']} | {r['compile_s']} | "
            f"{r['wall_s']} | {r['load_1min']} |"
        )
    sys.exit(0 if all(r["exit"] == 0 for r in rows) else 1)


if __name__ == "__main__":
    main()
