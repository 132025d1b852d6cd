"""Run the wall-clock (``timing``) tests and print the figures they measure.

The default test run leaves them out (pyproject.toml: ``-m 'not timing'``);
their logic is covered on a simulated clock by tests/test_fly_lockstep.py.
What they measure is real time on this machine: quote those figures from
this script's output, on an idle machine, not from a CI run::

    python benchmarks/timing_tests.py            # all of them (a few minutes)
    python benchmarks/timing_tests.py -k viviani # pytest arguments pass through

It runs ``python -m pytest -m timing -n 0 -s`` and, after pytest's own report,
prints the figure lines the tests print (reaction times, loop periods,
tracking errors) and each test's duration. Exit code: pytest's.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: lines the timing tests print with their figures
FIGURE = re.compile(
    r"(max position error|from the tlog|hold asked|1 kHz loop|forwarded \d+ VISION|x500 hover|"
    r"vehicle modes after|after the fault|error over)",
    re.IGNORECASE,
)


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    # -n 0: one test at a time, nothing beside it (the default run uses two workers)
    cmd = [sys.executable, "-m", "pytest", "-m", "timing", "-n", "0", "-s", "-q", "-p", "no:cacheprovider"]
    cmd += ["--durations=0", *args]
    print("$", " ".join(cmd), flush=True)
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    sys.stdout.write(proc.stdout[-20000:])
    sys.stderr.write(proc.stderr[-5000:])
    lines = proc.stdout.splitlines()
    figures = [
        line.strip()
        for line in lines
        if FIGURE.search(line) and not line.lstrip().startswith(("E ", ">")) and "print(" not in line
    ]
    print("\n== timing figures ==")
    for line in figures:
        print(" ", line)
    return proc.returncode


if __name__ == "__main__":
    raise SystemExit(main())
