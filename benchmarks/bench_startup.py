"""Start-up benchmark (issue 19, item 4): the wall time of whole ``gameflight`` commands, each a fresh process.

A user meets the command, not the library call: each run here is a new interpreter (the installed
``gameflight`` console script beside this Python, else ``python -m gameflight.cli``), so its imports,
pydantic model building, planning, flight check and the numba cache load are all in the figure.
Each command runs ``--repeat`` times (after one unmeasured warm-up run that fills the OS file cache and,
on a fresh environment, compiles the SITL kernel); best and median wall are printed beside the target, with
the load average before and after (the machine is shared: compare figures from one run). The CPU time
(user + system) of the process is printed too: on a loaded machine wall time is mostly waiting for a core,
and the CPU time is the figure that compares across loads (on an idle machine wall is about CPU + 0.05 s).
It says whether gameflight's modules have their bytecode (.pyc): an installed package does, an editable
checkout gets it on its first run unless PYTHONDONTWRITEBYTECODE is set (as on the shared machine), and without
it every run compiles the package from source (``python -m compileall gameflight`` once).

Targets (issue 19, on the idle 2-core machine): ``--help`` and ``--version`` < 0.3 s, ``plan viviani``
(with its flight check) < 1 s, ``sitl viviani`` < 1.5 s.

Run:  python benchmarks/bench_startup.py [--repeat N] [--only plan,sitl]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: (label, arguments after ``gameflight``, target wall s)
COMMANDS = [
    ("--help", ["--help"], 0.3),
    ("--version", ["--version"], 0.3),
    ("plan viviani", ["plan", "viviani"], 1.0),
    ("plan viviani --no-check", ["plan", "viviani", "--no-check"], None),
    ("sitl viviani", ["sitl", "viviani"], 1.5),
]


def gameflight_command() -> list[str]:
    """The console script installed beside this interpreter, as a user runs it; else ``-m gameflight.cli``."""
    script = Path(sys.executable).with_name("gameflight")
    if script.exists():
        return [str(script)]
    found = shutil.which("gameflight")
    return [found] if found else [sys.executable, "-m", "gameflight.cli"]


def run_once(cmd: list[str], cwd: Path) -> tuple[float, float]:
    """(wall s, CPU s = user + system) of one run of ``cmd`` in ``cwd``; a non-zero exit is an error."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {proc.returncode}:\n{err}")
    return wall, usage.ru_utime + usage.ru_stime


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="measured runs per command (default 7)")
    ap.add_argument("--only", default="", help="comma-separated words; run only commands whose label has one")
    args = ap.parse_args()
    base = gameflight_command()
    words = [w for w in args.only.split(",") if w]
    commands = [c for c in COMMANDS if not words or any(w in c[0] for w in words)]
    source = subprocess.run(
        [sys.executable, "-c", "import gameflight; print(gameflight.__file__)"], capture_output=True, text=True
    ).stdout.strip()
    print(f"command: {' '.join(base)}    python {sys.version.split()[0]}    cpus {os.cpu_count()}")
    print(f"gameflight from: {source}")
    package = Path(source).parent
    compiled = sum(1 for _ in package.rglob("__pycache__/*.pyc"))
    print(
        f"gameflight's bytecode: {compiled} .pyc files"
        + ("; PYTHONDONTWRITEBYTECODE is set" if os.environ.get("PYTHONDONTWRITEBYTECODE") else "")
        + ("" if compiled else " (every run compiles the package from source: python -m compileall first)")
    )
    print(f"load average (1, 5, 15 min) before: {load()}")
    print(
        f"{'command':<26} {'best s':>8} {'median s':>9} {'target s':>9}  {'best ok':>7}  {'CPU med s':>9}  load (1 min)"
    )
    with tempfile.TemporaryDirectory(prefix="bench_startup_") as tmp:
        cwd = Path(tmp)  # plan writes viviani.schedule.npz into the working folder
        for label, argv, target in commands:
            cmd = base + argv
            run_once(cmd, cwd)  # warm-up: file cache, and the kernel's compile on a fresh environment
            runs = [run_once(cmd, cwd) for _ in range(args.repeat)]
            walls = [w for w, _ in runs]
            best, median = min(walls), statistics.median(walls)
            cpu = statistics.median(c for _, c in runs)
            verdict = "-" if target is None else ("yes" if best < target else "NO")
            tgt = "-" if target is None else f"< {target:.1f}"
            print(
                f"{label:<26} {best:8.3f} {median:9.3f} {tgt:>9}  {verdict:>7}  {cpu:9.3f}  {os.getloadavg()[0]:.2f}",
                flush=True,
            )
    print(f"load average (1, 5, 15 min) after:  {load()}")


if __name__ == "__main__":
    main()
