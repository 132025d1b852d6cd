"""Re-run the commands whose figures README.md and docs/ quote, and fail on a difference (issue 21).

Each :data:`FIGURES` entry names the document, the text it quotes, the command that produces the figure, how
the figure is read from the command's ``--json`` output and how it is printed in the document; exact figures
must match exactly (the text the document holds is the text the command's value formats to). Timings are
checked within a stated band (:data:`TIMINGS`: wall time in a band, since a shared machine is noisy).

    python benchmarks/docs_check.py              # every figure; exit 1 and the differences if any
    python benchmarks/docs_check.py --cheap      # only the cheap ones (what tests/test_docs_check.py runs)
    python benchmarks/docs_check.py --json

Not every figure in the docs is covered yet: campaign tables, benchmarks' timings and the fault campaign are
quoted from their own benchmark scripts, which print the command they ran.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GAMEFLIGHT = [sys.executable, "-m", "gameflight.cli"]


@dataclass(frozen=True)
class Figure:
    """A figure a document quotes: ``doc`` contains ``fmt(read(json of command))``."""

    doc: str  #: path relative to the checkout
    command: tuple[str, ...]  #: gameflight arguments (``--json`` is added)
    read: Callable[[dict], float]
    fmt: Callable[[float], str]
    cheap: bool = True  #: seconds, not minutes


def _key(name: str) -> Callable[[dict], float]:
    return lambda d: d[name]


def _cm1(v: float) -> str:
    return f"{100 * v:.1f} cm"


FIGURES: tuple[Figure, ...] = (
    Figure("docs/robustness.md", ("sitl", "viviani"), _key("max_error_m"), repr),
    Figure("docs/paper-reproduction.md", ("sitl", "viviani"), _key("max_error_m"), repr),
    Figure("docs/robustness.md", ("sitl", "viviani_drag"), _key("max_error_m"), repr),
    Figure("docs/paper-reproduction.md", ("sitl", "viviani_drag"), _key("max_error_m"), repr),
    Figure("docs/planning.md", ("sitl", "viviani_px4"), _key("max_error_m"), repr),
    Figure("docs/planning.md", ("sitl", "viviani_px4"), _key("max_error_m"), lambda v: f"{100 * v:.2f} cm"),
    Figure("docs/sitl.md", ("sitl", "viviani_thrust", "--no-hover-estimator"), _key("max_error_m"), _cm1),
    Figure(
        "docs/sitl.md",
        ("sitl", "viviani_thrust", "--no-hover-estimator", "--no-disturbance-observer"),
        _key("max_error_m"),
        _cm1,
    ),
)


@dataclass(frozen=True)
class Timing:
    """A wall time a document quotes, checked within ``[low_s, high_s]`` (the band the document states)."""

    doc: str
    command: tuple[str, ...]
    low_s: float
    high_s: float


#: docs/planning.md: "14.0, 14.2 and 16.9 s wall ... at load average 10.9"; the band is wide on purpose
TIMINGS: tuple[Timing, ...] = (Timing("docs/planning.md", ("plan", "viviani", "-o", "/tmp/docs_check.npz"), 0.5, 40.0),)


def _run_json(args: tuple[str, ...]) -> dict:
    r = subprocess.run([*GAMEFLIGHT, *args, "--json"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        raise RuntimeError(f"gameflight {' '.join(args)} --json exited {r.returncode}: {r.stderr.strip()}")
    return json.loads(r.stdout)


def check(*, cheap_only: bool = False, timings: bool = True) -> list[dict]:
    """One dict per figure checked: doc, command, expected text, whether the document holds it."""
    cache: dict[tuple[str, ...], dict] = {}
    out = []
    for f in FIGURES:
        if cheap_only and not f.cheap:
            continue
        if f.command not in cache:
            cache[f.command] = _run_json(f.command)
        text = f.fmt(f.read(cache[f.command]))
        found = text in (ROOT / f.doc).read_text(encoding="utf-8")
        out.append({"doc": f.doc, "command": "gameflight " + " ".join(f.command), "text": text, "ok": found})
    if timings and not cheap_only:
        for t in TIMINGS:
            t0 = time.perf_counter()
            subprocess.run([*GAMEFLIGHT, *t.command], cwd=ROOT, capture_output=True, timeout=900, check=True)
            wall = time.perf_counter() - t0
            out.append(
                {
                    "doc": t.doc,
                    "command": "gameflight " + " ".join(t.command),
                    "text": f"{wall:.1f} s in [{t.low_s}, {t.high_s}] s",
                    "ok": t.low_s <= wall <= t.high_s,
                }
            )
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cheap", action="store_true", help="only the cheap figures, no timings")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = check(cheap_only=args.cheap)
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        for r in rows:
            print(f"{'ok  ' if r['ok'] else 'DIFF'} {r['doc']}: {r['text']!r} <- {r['command']}")
        bad = sum(not r["ok"] for r in rows)
        print(f"{len(rows)} figures checked, {bad} differ")
    return 1 if any(not r["ok"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
