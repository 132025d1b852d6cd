"""Start-up (issue 19, item 4): a command loads the heavy packages it uses and no others.

No wall clock here (benchmarks/bench_startup.py times the commands): each case runs in a fresh interpreter,
does what a command does (imports its modules, or runs the command itself in-process) and reports which of the
heavy modules are in ``sys.modules`` afterwards. What each one costs a cold start, measured with
``python -X importtime`` on the 2-core machine: scipy.interpolate ~1 s (it imports scipy.special and
scipy.optimize), gameflight.config.campaign ~0.3 s (its distributions, beside the campaign service's dask),
numba ~0.3 s plus ~0.4 s to load a cached function, matplotlib, pymavlink's mavutil and its dialects, mavsdk.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from conftest import ROOT

#: heavy modules no start-up path below may load (each is used by some other command)
HEAVY = (
    "scipy.interpolate",
    "scipy.optimize",
    "matplotlib",
    "numba",
    "gameflight.sim.kernel",
    "distributed",
    "dask",
    "gameflight.config.campaign",
    "gameflight.services.campaign",
    "pymavlink.mavutil",
    "mavsdk",
)

PROBE = """
import json, sys
{body}
print("\\n@@" + json.dumps(sorted(m for m in {heavy!r} if m in sys.modules)))
"""


def _loaded(body: str, cwd=ROOT) -> list[str]:
    """The modules of :data:`HEAVY` in ``sys.modules`` after ``body`` ran in a fresh interpreter."""
    code = PROBE.format(body=body, heavy=HEAVY)
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout.rsplit("\n@@", 1)[1])


def _command(*argv: str) -> str:
    """A body that runs ``gameflight ARGV`` in-process (its exit code must be 0)."""
    return (
        f"sys.argv = ['gameflight', *{list(argv)!r}]\n"
        "from gameflight.cli.app import main\n"
        "try:\n    main()\nexcept SystemExit as e:\n    assert e.code in (0, None), e.code\n"
    )


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["plan", "--help"], ["sitl", "--help"]])
def test_help_and_version_load_no_heavy_module(argv):
    assert _loaded(_command(*argv)) == []


def test_plan_imports_no_heavy_module():
    """What ``gameflight plan`` imports (its command body's modules): none of them. Its flight check loads the
    compiled engine when it flies (numba: :func:`gameflight.sim.batch._kernel`), never by an import."""
    assert _loaded("import gameflight.cli.app, gameflight.cli.render, gameflight.services.plan") == []


def test_plan_without_its_check_runs_without_a_heavy_module(tmp_path):
    """The whole command, planning included: the reference, the game and the schedule need none of them."""
    out = tmp_path / "viviani.schedule.npz"
    assert _loaded(_command("plan", "viviani", "--no-check", "-o", str(out)), cwd=tmp_path) == []
    assert out.is_file()


def test_plan_with_its_check_loads_the_engine_and_nothing_else(tmp_path):
    out = tmp_path / "viviani.schedule.npz"
    loaded = _loaded(_command("plan", "viviani", "-o", str(out)), cwd=tmp_path)
    assert loaded == ["gameflight.sim.kernel", "numba"]


def test_sitl_loads_the_engine_and_nothing_else(tmp_path):
    """``gameflight sitl viviani``, flown: the compiled engine, no campaign, plots, scipy.interpolate or MAVLink."""
    assert _loaded(_command("sitl", "viviani", "--json"), cwd=tmp_path) == ["gameflight.sim.kernel", "numba"]


def test_the_probe_sees_a_heavy_module_when_one_is_imported():
    """The check is not vacuous: the campaign service does load the campaign configuration (and dask's client
    is imported only when a campaign runs on a cluster)."""
    loaded = _loaded("import gameflight.services.campaign")
    assert "gameflight.config.campaign" in loaded and "gameflight.services.campaign" in loaded
