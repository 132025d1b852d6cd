"""Fault campaign: `gameflight fly` against the simulated PX4 vehicle through a faulty link, with figures.

The scenarios, the relay watchers and the fuzz worker live in
``tests/support/campaign.py`` (shared with the fault tests); this script
flies them and prints the table (what each row measures: that module's docstring).

    .venv/bin/python benchmarks/fault_campaign.py                  # every scenario, a Markdown table
    .venv/bin/python benchmarks/fault_campaign.py --only loss30,fuzz --json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from support.campaign import outcome_cell, run_scenario, scenarios, table  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="comma-separated scenario names")
    ap.add_argument("--fuzz-rate", type=float, default=7000.0, help="fuzzed datagrams per second in each fuzz scenario")
    ap.add_argument("--out", type=Path, help="folder for the logs (default: a temporary one)")
    ap.add_argument("--json", action="store_true", help="print every figure as JSON")
    ap.add_argument("--save", type=Path, help="also write every figure as JSON to this file")
    ap.add_argument(
        "--seeds", type=int, default=1, help="fly each scenario this many times (relay seeds 1, 2, ...): outcome rates"
    )
    args = ap.parse_args(argv)
    chosen = scenarios(args.fuzz_rate)
    if args.only:
        names = set(args.only.split(","))
        chosen = [s for s in chosen if s.name in names]
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        base = args.out or Path(tmp)
        runs = [(sc, i) for sc in chosen for i in range(args.seeds)]
        for sc, i in runs:
            if args.seeds > 1:
                sc = dataclasses.replace(sc, name=f"{sc.name}#{i + 1}", seed=sc.seed + i)
            t0 = time.monotonic()
            r = run_scenario(sc, base / sc.name)
            r["wall_s"] = time.monotonic() - t0
            results.append(r)
            print(
                f"# {sc.name}: {r.get('reason')} exit {r.get('fly_exit')} | {outcome_cell(r)} | "
                f"fuzz {r.get('fuzz', {}).get('total', 0)} "
                f"| vehicle {r['vehicle']} | fly link {r.get('fly_link')} pose {r.get('fly_pose')} | "
                f"{r['wall_s']:.0f} s",
                file=sys.stderr,
                flush=True,
            )
    if args.save:
        args.save.write_text(json.dumps(results, indent=2, default=str))
    if args.json:
        print(json.dumps(results, indent=2, default=str))
    else:
        print(table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
