"""Missions and vehicles that travel with the package (issue 14, item 3).

The wheel is really built (``pip wheel .``) and really installed into a fresh virtual
environment; the commands then run from a folder far from the checkout. The fresh
environment gets the dependencies through a ``.pth`` line naming this environment's
site-packages (a plain path: its editable-install hook is not run), so nothing is
downloaded and only the wheel's gameflight can be imported.
(benchmarks/install_check.sh does the same with a real ``pip install .`` and every
dependency installed from the index.)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT, run_gameflight

# slow (a wheel built, a venv installed) but not ``realtime``: processes without sockets or wall-clock bounds (their
# timeouts are minutes), so they balance on any worker
pytestmark = pytest.mark.slow


def _shipped_sources() -> dict[str, bytes]:
    out = {}
    for sub in ("missions", "configs/vehicles", "campaigns"):
        for path in sorted((ROOT / sub).glob("*.yaml")):
            out[f"gameflight/shipped/{sub}/{path.name}"] = path.read_bytes()
    return out


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel of this checkout, built as ``pip install .`` builds it (build isolation, setup.py's step)."""
    out = tmp_path_factory.mktemp("wheel")
    had_build = (ROOT / "build").exists()
    had_egg_info = (ROOT / "gameflight.egg-info").exists()
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q", "-w", str(out)],
        check=True,
        capture_output=True,
        timeout=180,
    )
    if not had_build:
        assert not (ROOT / "build").exists(), "building the wheel left build/ in the checkout"
    if not had_egg_info:
        assert not (ROOT / "gameflight.egg-info").exists(), "building the wheel left gameflight.egg-info/ behind"
    (whl,) = out.glob("gameflight-*.whl")
    return whl


@pytest.fixture(scope="module")
def installed(tmp_path_factory, wheel) -> Path:
    """A fresh venv with only the wheel's gameflight (dependencies seen through a .pth); its bin/ folder."""
    venv = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    purelib = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    (Path(purelib) / "zz_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps", str(wheel)],
        check=True,
        capture_output=True,
        timeout=180,
    )
    return venv / "bin"


def _run(bindir: Path, *args, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update({"COLUMNS": "160", "NO_COLOR": "1", "PATH": f"{bindir}{os.pathsep}{env.get('PATH', '')}"})
    return subprocess.run(
        [str(bindir / "gameflight"), *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        stdin=subprocess.DEVNULL,
    )


def test_the_wheel_carries_exactly_the_shipped_files(wheel):
    """One copy of each file: the wheel's are byte for byte the checkout's missions/ and configs/vehicles/."""
    want = _shipped_sources()
    assert len(want) >= 9
    with zipfile.ZipFile(wheel) as z:
        got = {n: z.read(n) for n in z.namelist() if n.startswith("gameflight/shipped/")}
    assert got == want


def test_installed_package_plans_a_shipped_mission_by_name_from_any_folder(installed, tmp_path):
    """By name from a folder far from the checkout. `--no-check`: the flight check would compile the installed
    copy's SITL kernel (numba caches per source file: a minute of a unit test's time); the installed package
    flying `sitl viviani` is benchmarks/install_check.py's (a real `pip install .`)."""
    res = _run(installed, "plan", "viviani", "--no-check", "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["mission"] == "viviani" and summary["alpha"] == 0.01
    listed = json.loads(_run(installed, "missions", "--json", cwd=tmp_path).stdout)
    names = {m["name"]: m for m in listed["missions"]}
    assert {"viviani", "viviani_drag", "viviani_experiment", "helix"} <= set(names)
    assert names["viviani"]["file"].startswith(str(installed.parent))  # the venv's copy, not the checkout's
    assert names["viviani"]["file"].endswith("/gameflight/shipped/missions/viviani.yaml")
    assert {v["name"] for v in listed["vehicles"]} >= {"quad_690g", "x500"}
    # plan by name writes the schedule in the working folder, never into the installed package
    res = _run(installed, "plan", "helix", "--no-check", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "helix.schedule.npz").is_file()


def test_installed_package_ships_the_campaign_by_name(installed, tmp_path):
    """The campaign is package data, listed and named like missions; a misspelt name is refused with the reason.
    Flying it (`campaign viviani_uncertain`, `sitl --from-campaign viviani_uncertain`) compiles the installed
    copy's SITL kernel (numba caches per source file): benchmarks/install_check.py does that with a real
    `pip install .`."""
    listed = json.loads(_run(installed, "missions", "--json", cwd=tmp_path).stdout)
    (camp,) = [c for c in listed["campaigns"] if c["name"] == "viviani_uncertain"]
    assert camp["file"].startswith(str(installed.parent))  # the venv's copy, not the checkout's
    assert camp["file"].endswith("/gameflight/shipped/campaigns/viviani_uncertain.yaml")
    assert (Path(camp["file"]).parent.parent / "missions" / "viviani.yaml").is_file()  # its ../missions/viviani.yaml
    res = _run(installed, "campaign", "viviani_uncertainn", cwd=tmp_path)
    assert (
        res.returncode == 2 and "neither a file nor a shipped campaign" in res.stderr and "Traceback" not in res.stderr
    )


def test_installed_package_resolves_a_bare_vehicle_name(installed, tmp_path):
    """``vehicle: quad_690g`` in a user's own mission, with no configs/ folder anywhere near it."""
    text = (ROOT / "missions" / "helix.yaml").read_text()
    assert "vehicle: ../configs/vehicles/quad_690g.yaml" in text
    mine = tmp_path / "mine.yaml"
    mine.write_text(text.replace("vehicle: ../configs/vehicles/quad_690g.yaml", "vehicle: quad_690g"))
    res = _run(installed, "plan", mine, "--no-check", "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["vehicle"] == "quad_690g"
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("vehicle: ../configs/vehicles/quad_690g.yaml", "vehicle: quad_999"))
    res = _run(installed, "plan", bad, "--no-check", cwd=tmp_path)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "quad_999" in res.stderr and "quad_690g, x500" in res.stderr


def test_editable_install_names_the_checkouts_missions(tmp_path):
    """The development install reads the source tree: the same names work from any folder."""
    res = run_gameflight("missions", "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    files = {m["name"]: m["file"] for m in json.loads(res.stdout)["missions"]}
    assert files["viviani"] == str(ROOT / "missions" / "viviani.yaml")
    res = run_gameflight("plan", "viviani.yaml", "--json", cwd=tmp_path)  # the suffix may be given
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "viviani.schedule.npz").is_file()


def test_a_name_that_is_neither_file_nor_shipped_mission_is_refused(tmp_path):
    res = run_gameflight("sitl", "vivianni", cwd=tmp_path)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "'vivianni' is neither a file nor a shipped mission" in res.stderr and "viviani_drag" in res.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_shipped_mission_copied_elsewhere_is_told_how_to_name_its_vehicle(tmp_path):
    """Copied out of missions/, a shipped mission's ../configs/vehicles/quad_690g.yaml is not found: the message
    says to name the shipped vehicle, and with that one line changed the copy plans."""
    mine = tmp_path / "helix.yaml"
    mine.write_text((ROOT / "missions" / "helix.yaml").read_text())
    res = run_gameflight("plan", mine, cwd=tmp_path)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "to use the shipped one, say vehicle: quad_690g" in " ".join(res.stderr.split())
    mine.write_text(mine.read_text().replace("vehicle: ../configs/vehicles/quad_690g.yaml", "vehicle: quad_690g"))
    res = run_gameflight("plan", mine, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
