"""Bounded input through the real CLI (issue 11, item 7): every case is exit 2 with a message, no traceback,
nothing written.

Sizes are checked before a byte is read (a 3 GB sparse mission, a CSV reference over the limit), special
files are refused (a FIFO would hang, ``/dev/zero`` would fill memory), markup in a value prints literally,
a value its YAML constructor refuses (a 5000-digit integer, a date that does not exist) is named by field,
and a vehicle path that is not a YAML file is never read, so its content cannot be echoed.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VIVIANI = ROOT / "missions" / "viviani.yaml"
VEHICLE = ROOT / "configs" / "vehicles" / "quad_690g.yaml"


def gameflight(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gameflight.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def mission_text(source: Path = VIVIANI, **replace: str) -> str:
    """A mission (Viviani's) with lines replaced by key (``alpha="alpha: 3"``), its vehicle an absolute path."""
    lines = []
    for line in source.read_text().splitlines():
        key = line.strip().split(":")[0]
        if key in replace:
            indent = line[: len(line) - len(line.lstrip())]
            line = indent + replace.pop(key)
        elif key == "vehicle":
            line = f"vehicle: {VEHICLE}"
        lines.append(line)
    assert not replace, f"no such lines: {replace}"
    return "\n".join(lines) + "\n"


def refused(result: subprocess.CompletedProcess, *fragments: str) -> str:
    out = result.stdout + result.stderr
    assert result.returncode == 2, out
    assert "Traceback" not in out, out
    flat = " ".join(result.stderr.split())  # the console wraps long lines
    joined = "".join(result.stderr.split())  # and may cut a long path at a wrap
    for fragment in fragments:
        assert fragment in flat or "".join(fragment.split()) in joined, flat
    return flat


def plan_refused(tmp_path: Path, mission: Path, *fragments: str) -> str:
    out = tmp_path / "out.npz"
    flat = refused(gameflight("plan", str(mission), "-o", str(out)), *fragments)
    assert not out.exists() and not list(tmp_path.glob("*.npz*"))  # nothing written, not even a temporary file
    return flat


# ------------------------------------------------------------------ sizes and special files
def test_a_sparse_3_gb_mission_is_refused_before_reading(tmp_path):
    big = tmp_path / "big.yaml"
    with open(big, "wb") as fh:
        fh.truncate(3_000_000_000)  # sparse: no disk used; read whole it would take 3 GB of memory
    t0 = time.monotonic()
    plan_refused(tmp_path, big, "mission file is 3000000000 bytes, more than the 1000000 allowed")
    assert time.monotonic() - t0 < 30.0


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_as_mission_is_refused_without_hanging(tmp_path):
    fifo = tmp_path / "mission.yaml"
    os.mkfifo(fifo)
    plan_refused(tmp_path, fifo, "mission file is a FIFO (named pipe), not a regular file")


def test_a_device_or_a_directory_as_mission_is_refused(tmp_path):
    plan_refused(tmp_path, Path("/dev/zero"), "mission file is a device, not a regular file")
    plan_refused(tmp_path, tmp_path, "mission file is a directory")


def _csv_mission(tmp_path: Path, csv_path: Path | str) -> Path:
    text = mission_text(kind="kind: csv", a=f"file: {csv_path}", z0="# z0", period_s="# period_s")
    m = tmp_path / "csv.yaml"
    m.write_text(text)
    return m


@pytest.mark.parametrize("special", ["/dev/zero", "fifo", "dir"])
def test_a_special_file_as_csv_reference_is_refused(tmp_path, special):
    if special == "fifo":
        target = tmp_path / "ref.csv"
        os.mkfifo(target)
        kind = "a FIFO (named pipe)"
    elif special == "dir":
        target = tmp_path / "refdir"
        target.mkdir()
        kind = "a directory"
    else:
        target, kind = Path(special), "a device"
    flat = plan_refused(tmp_path, _csv_mission(tmp_path, target), "reference CSV is", kind)
    assert "reference" in flat


def test_a_csv_reference_over_the_limit_is_refused_before_reading(tmp_path):
    from gameflight.config.csv_reference import MAX_CSV_BYTES

    big = tmp_path / "big.csv"
    with open(big, "wb") as fh:
        fh.write(b"t,x,y,z,yaw\n")
        fh.truncate(MAX_CSV_BYTES + 1)
    plan_refused(tmp_path, _csv_mission(tmp_path, big), f"reference CSV is {MAX_CSV_BYTES + 1} bytes, more than the")


# ------------------------------------------------------------------ values that used to escape as tracebacks
def test_markup_in_a_value_is_printed_literally(tmp_path):
    m = tmp_path / "markup.yaml"
    m.write_text(mission_text(alpha='alpha: "[/bold]"'))
    plan_refused(tmp_path, m, "game.alpha", "(got '[/bold]')")


def test_markup_in_the_mission_name_prints_literally_and_plans(tmp_path):
    m = tmp_path / "named.yaml"
    m.write_text(mission_text(name='name: "[bold]x[/y] [red]"'))
    out = tmp_path / "named.npz"
    r = gameflight("plan", str(m), "-o", str(out))
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stdout + r.stderr
    assert "gameflight plan: [bold]x[/y] [red]" in r.stdout
    assert out.exists()


def test_a_5000_digit_integer_is_named_by_field(tmp_path):
    m = tmp_path / "digits.yaml"
    m.write_text(mission_text(alpha="alpha: " + "1" * 5000))
    plan_refused(tmp_path, m, "digits.yaml:16: game.alpha:", "limit (4300 digits)", "5000 characters")


def test_a_date_that_does_not_exist_is_named_by_field(tmp_path):
    m = tmp_path / "date.yaml"
    m.write_text(mission_text(description="description: 2024-13-45"))
    plan_refused(tmp_path, m, "description:", "month must be in 1..12")


@pytest.mark.parametrize(
    "source, replace, field",
    [
        ("figure_eight", {"period_s": "period_s: 1.0e-300"}, "reference: cannot be built"),  # numpy OverflowError
        ("waypoints", {"times_s": "times_s: [0.0, 6.0, 12.0, 1.0e+308]"}, "yaw: cannot be built"),  # scipy ValueError
    ],
)
def test_extreme_numbers_are_named_not_tracebacks(tmp_path, source, replace, field):
    m = tmp_path / "extreme.yaml"
    m.write_text(mission_text(ROOT / "missions" / f"{source}.yaml", **replace))
    plan_refused(tmp_path, m, field)


def test_a_vehicle_path_that_is_not_yaml_is_never_read(tmp_path):
    secret = tmp_path / "secret"
    secret.write_text("root:x:0:0:TOP-SECRET-LINE:/root:/bin/bash\nkey: hunter2\n")
    for target in (str(secret), "/etc/passwd"):
        m = tmp_path / "vehicle.yaml"
        m.write_text(mission_text(vehicle=f"vehicle: {target}"))
        r = gameflight("plan", str(m), "-o", str(tmp_path / "out.npz"))
        flat = refused(r, "vehicle: vehicle file not found")
        assert "TOP-SECRET" not in flat and "hunter2" not in flat and "root:x" not in flat
    assert not (tmp_path / "out.npz").exists()


def test_fly_refuses_the_same_inputs_before_any_link(tmp_path):
    m = tmp_path / "markup.yaml"
    m.write_text(mission_text(alpha='alpha: "[/bold]"'))
    r = gameflight("fly", str(m), "--connection", "udpin:127.0.0.1:0", "--log-dir", str(tmp_path / "log"))
    refused(r, "game.alpha", "[/bold]")
    assert not (tmp_path / "log").exists()
