"""A real ``pip install .`` (not editable) into a fresh virtual environment, then the shipped missions from /tmp.

    python benchmarks/install_check.py

The documented check of issue 14, item 3 (docs/missions.md, "Shipped missions"): every
dependency is installed from the package index into an empty venv (a minute or more),
the commands run from a temporary folder far from the checkout, and the checkout must
have no ``build/`` afterwards. tests/test_shipped.py checks the same quickly, with the
dependencies borrowed from the development environment.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    print("$", " ".join(cmd), flush=True)
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=1800)


def main() -> int:
    had_build = (ROOT / "build").exists()
    with tempfile.TemporaryDirectory(prefix="gameflight-install-") as tmp:
        tmp = Path(tmp)
        venv, work = tmp / "venv", tmp / "work"
        work.mkdir()
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        t0 = time.monotonic()
        res = _run([str(venv / "bin" / "pip"), "install", "-q", "."], cwd=ROOT)
        if res.returncode != 0:
            print(res.stdout, res.stderr)
            return 1
        print(f"pip install . took {time.monotonic() - t0:.0f} s")
        gf = str(venv / "bin" / "gameflight")
        checks = {
            "--version": [gf, "--version"],
            "missions": [gf, "missions", "--json"],
            "sitl viviani": [gf, "sitl", "viviani", "--json"],
            "plan viviani_drag": [gf, "plan", "viviani_drag", "--json"],
            "campaign viviani_uncertain": [gf, "campaign", "viviani_uncertain", "--flights", "1", "--workers", "1",
                                           "--no-figures", "--json", "-o", str(work / "campaign")],
            "sitl --from-campaign": [gf, "sitl", "viviani", "--from-campaign", "viviani_uncertain", "--flight", "0",
                                     "--controller", "game", "--json"],
        }  # fmt: skip
        failed = 0
        for name, cmd in checks.items():
            res = _run(cmd, cwd=work)
            ok = res.returncode == 0 and "Traceback" not in res.stderr
            failed += not ok
            first = res.stdout.strip().splitlines()[0] if res.stdout.strip() else res.stderr.strip()
            print(f"  {'ok' if ok else 'FAILED'} {name}: exit {res.returncode}; {first[:100]}")
            if name == "sitl viviani" and ok:
                s = json.loads(res.stdout)
                print(f"  sitl viviani: rms error {s['rms_error_m'] * 100:.3f} cm over {s['window_s']}")
        left = sorted(p.name for p in work.iterdir())
        print(f"  files written in the working folder: {left}")
        if not had_build and (ROOT / "build").exists():
            print("  FAILED: pip install . left build/ in the checkout")
            failed += 1
        else:
            print("  no build/ left in the checkout" if not had_build else "  (build/ was there before)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
