"""Logs degrade, never crash; log paths cannot be abused (issue 11, item 6).

A write that fails (a full disk: a file object raising ENOSPC after N bytes here, and in the real-process
test a file-size limit, RLIMIT_FSIZE, which makes the kernel refuse writes with EFBIG as a full disk
refuses them with ENOSPC) becomes one warning and a count: the flight goes on and ends as it would have.
Logs are created with O_EXCL | O_NOFOLLOW (a planted symbolic link is refused, its target untouched), the
default folder is ``flights/SANITISED-NAME-TIME-RANDOM`` created exclusively, and a log folder that cannot
be written is exit 2 before anything is opened.
"""

from __future__ import annotations

import errno
import functools
import io
import json
import os
import re
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from gameflight.errors import InputError
from gameflight.link.logfile import LogSink, create_log, make_log_dir, safe_name
from gameflight.sim.log import CsvLogWriter
from support.procs import air_start_args

#: real processes, real sockets or wall-clock bounds: the xdist group "realtime" (tests/conftest.py)
pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[1]
VIVIANI = ROOT / "missions" / "viviani.yaml"
VEHICLE = ROOT / "configs" / "vehicles" / "quad_690g.yaml"
GAMEFLIGHT = [sys.executable, "-m", "gameflight.cli"]


class FullDisk:
    """A file object that accepts ``capacity`` bytes (or characters), then raises OSError(ENOSPC) like a full disk."""

    def __init__(self, capacity: int, binary: bool = False):
        self.capacity, self.closed = capacity, False
        self.buf = io.BytesIO() if binary else io.StringIO()
        self.failures = 0

    def write(self, data):
        if self.buf.tell() + len(data) > self.capacity:
            self.failures += 1
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self.buf.write(data)

    def flush(self):
        pass

    def close(self):
        self.closed = True


def _mission(tmp_path: Path, **extra: str) -> Path:
    text = VIVIANI.read_text().replace("vehicle: ../configs/vehicles/quad_690g.yaml", f"vehicle: {VEHICLE}")
    for key, value in extra.items():
        if key == "name":
            text = text.replace("name: viviani", f"name: {value}")
        else:
            text += f"{key}: {value}\n"
    path = tmp_path / "mission.yaml"
    path.write_text(text)
    return path


# ------------------------------------------------------------------ write failures: a warning and a count
def test_a_full_disk_under_the_csv_log_is_a_warning_and_a_count(tmp_path):
    warnings: list[str] = []
    disk = FullDisk(2000)
    log = CsvLogWriter(tmp_path / "flight.csv", ("pose_age_s",), meta={"m": 1}, on_warning=warnings.append, stream=disk)
    for i in range(100):
        log.write_row({"t": i * 0.005, "x": 1.0, "pose_age_s": 0.001})  # never raises
        log.flush()
    log.close()
    health = log.health()
    assert 0 < health["rows"] < 100 and health["rows"] + health["rows_dropped"] == 100
    assert health["errors"] >= 1 and "No space left on device" in health["error"]
    assert len(warnings) == 1 and "the CSV log" in warnings[0] and "the flight goes on" in warnings[0]
    assert disk.failures == 1  # stopped at the first failure: no retry storm against a full disk
    assert not (tmp_path / "flight.csv").exists()  # the stream was given: the path was not created


def test_a_full_disk_under_the_tlog_is_a_warning_and_a_count(tmp_path):
    from gameflight.link.connection import MavConnection

    warnings: list[str] = []
    conn = MavConnection("udpin:127.0.0.1:0", tlog=tmp_path / "flight.tlog", on_warning=warnings.append)
    try:
        disk = FullDisk(500, binary=True)
        conn._tlog._fh.close()
        conn._tlog._fh = disk  # the disk fills
        for _ in range(50):
            conn.send_heartbeat()  # every message sent is logged; none raises
        assert conn.stats.sent == 50 and conn.stats.tlog_errors == 1 and disk.failures == 1
        assert len(warnings) == 1 and "the telemetry log" in warnings[0]
    finally:
        conn.close()


def test_log_sink_close_never_raises_and_counts():
    class FailsOnClose(FullDisk):
        def close(self):
            if not self.closed:
                self.closed = True
                raise OSError(errno.ENOSPC, "No space left on device")

    sink = LogSink(FailsOnClose(10**6), "the test log")
    sink.write("abc")
    sink.close()
    assert sink.errors == 1 and sink.closed


def test_a_lockstep_flight_completes_when_the_csv_disk_fills(monkeypatch):
    """The whole assembly (services.fly.fly_over) with the CSV's disk full after 20 kB: the flight completes."""
    sys.path.insert(0, str(ROOT / "tests"))
    from gameflight.config.fly import FlyConfig
    from gameflight.config.mission import load_mission
    from gameflight.planner import plan
    from gameflight.services import fly as fly_service
    from support.lockstep import Lockstep

    mission = load_mission(VIVIANI)
    schedule = plan(mission)
    cfg = fly_service.flight_config(mission, hold_s=0.2)
    cfg = FlyConfig.model_validate({**cfg.model_dump(), "spin_s": 0.0, "send_lead_s": 0.0})
    disk = FullDisk(20_000)
    monkeypatch.setattr(fly_service, "CsvLogWriter", functools.partial(CsvLogWriter, stream=disk))
    with Lockstep(mission, schedule, cfg) as ls:
        run = ls.fly(arm=True)
    assert run.error is None and run.result is not None
    assert run.result.reason.key == "completed", run.result.detail
    assert run.result.handover_acked is True
    warnings = [text for level, text in run.events if level == "warning"]
    assert len(warnings) == 1 and "No space left on device" in warnings[0]
    assert disk.failures == 1


# ------------------------------------------------------------------ paths: symlinks, names, folders
def test_a_planted_symlink_is_never_followed(tmp_path):
    from gameflight.link.connection import MavConnection

    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    logs = tmp_path / "logs"
    logs.mkdir()
    for name in ("flight.csv", "flight.tlog", "summary.json"):
        (logs / name).symlink_to(victim)
    with pytest.raises(InputError, match="is a symbolic link: refusing"):
        CsvLogWriter(logs / "flight.csv")
    with pytest.raises(InputError, match="is a symbolic link: refusing"):
        MavConnection("udpin:127.0.0.1:0", tlog=logs / "flight.tlog")
    with pytest.raises(InputError, match="is a symbolic link"):
        create_log(logs / "summary.json", replace=True)
    assert victim.read_text() == "precious\n"
    # a regular file is replaced by a new one (a hard link's target is not truncated)
    hard = logs / "hard.csv"
    os.link(victim, hard)
    with create_log(hard, replace=True) as fh:
        fh.write("new\n")
    assert victim.read_text() == "precious\n" and hard.read_text() == "new\n"


def test_fly_with_a_planted_symlink_in_its_log_folder_is_exit_2(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "flight.tlog").symlink_to(victim)
    r = subprocess.run(
        GAMEFLIGHT + ["fly", str(VIVIANI), "--connection", "udpin:127.0.0.1:0", "--log-dir", str(logs)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2, r.stdout + r.stderr
    assert "is a symbolic link: refusing" in " ".join(r.stderr.split()) and "Traceback" not in r.stderr
    assert victim.read_text() == "precious\n"


def test_log_folder_names_are_sanitised():
    assert safe_name("../../escape/pwn") == "escape_pwn"
    assert safe_name("..") == "flight" and safe_name("") == "flight"
    assert safe_name("a b/c\\d\x00e") == "a_b_c_d_e"


def test_the_default_log_folder_stays_under_flights_and_is_unpredictable(tmp_path):
    a = make_log_dir(tmp_path / "flights", "../../escape/pwn", "20260101T000000Z")
    b = make_log_dir(tmp_path / "flights", "../../escape/pwn", "20260101T000000Z")
    assert a != b and a.parent == b.parent == tmp_path / "flights"
    assert a.name.startswith("escape_pwn-20260101T000000Z-") and len(a.name) > len("escape_pwn-20260101T000000Z-")
    assert (a.stat().st_mode & 0o777) == 0o700
    assert not (tmp_path.parent / "escape").exists()


def test_fly_puts_a_traversal_name_under_flights(tmp_path):
    mission = _mission(tmp_path, name='"../../escape/pwn"')
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    r = subprocess.run(
        GAMEFLIGHT + ["fly", str(mission), "--connection", "udpin:127.0.0.1:0", "--heartbeat-timeout", "0.5"],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 3, r.stdout + r.stderr  # no autopilot: it got as far as the link
    # the folder was made under flights/ with the sanitised name (announced), then removed again: nothing was
    # logged in it (issue 14: a failed set-up leaves no empty log folder)
    out = " ".join(r.stdout.split())
    made = re.search(r"logs in (\S+)", out).group(1)
    assert Path(made).parent == Path("flights") and Path(made).name.startswith("escape_pwn-"), out
    assert f"the empty log folder {made} was removed" in out
    assert not (work / "flights").exists()
    assert not (tmp_path / "escape").exists() and not (work / "escape").exists()


def _unwritable_dirs(tmp_path: Path) -> list[Path]:
    dirs = []
    if Path("/proc/self").is_dir():
        dirs.append(Path("/proc/self"))  # exists; nobody, root included, can create a file in it
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        dirs.append(ro)
    return dirs


def test_an_unwritable_log_folder_is_exit_2(tmp_path):
    dirs = _unwritable_dirs(tmp_path)
    if not dirs:
        pytest.skip("no unwritable folder to try")
    for d in dirs:
        r = subprocess.run(
            GAMEFLIGHT + ["fly", str(VIVIANI), "--connection", "udpin:127.0.0.1:0", "--log-dir", str(d)],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 2, r.stdout + r.stderr
        assert f"cannot write in the log folder {d}" in " ".join(r.stderr.split()) and "Traceback" not in r.stderr


def test_a_summary_that_cannot_be_written_is_a_warning(tmp_path):
    from gameflight.services.fly import _write_summary

    events: list[tuple[str, str]] = []
    _write_summary(Path("/proc/self/summary.json"), {"reason": "completed"}, lambda *e: events.append(e))
    assert len(events) == 1 and events[0][0] == "warning" and "summary not written" in events[0][1]
    _write_summary(tmp_path / "summary.json", {"reason": "completed"}, lambda *e: events.append(e))
    assert json.loads((tmp_path / "summary.json").read_text()) == {"reason": "completed"} and len(events) == 1


# ------------------------------------------------------------------ a real flight on a disk that fills
def _limit_file_size(limit_bytes: int):
    def preexec() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of the signal (kept across exec)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return preexec


@pytest.mark.slow
def test_real_flight_goes_on_when_its_logs_cannot_grow(tmp_path):
    """sitl --mavlink + fly as processes; fly's files may not grow past 64 kB (RLIMIT_FSIZE: writes fail EFBIG).

    Before: a traceback (exit 1) 1 s into offboard, one Hold sent without waiting for its ACK, no summary.
    Now: warnings, the schedule flown, Hold acknowledged, exit 0, the summary written with the counts.
    """
    import socket

    mission = _mission(tmp_path, horizon_s="3.0")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    logs = tmp_path / "logs"
    limit = 64_000
    vehicle = subprocess.Popen(
        GAMEFLIGHT
        + ["sitl", str(mission), "--mavlink", f"udpout:127.0.0.1:{port}", "--duration", "60"]
        # started in the air at the reference's start: the point is the logs, not the take-off
        + air_start_args(mission),
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        r = subprocess.run(
            GAMEFLIGHT
            + ["fly", str(mission), "--connection", f"udpin:127.0.0.1:{port}", "--arm", "--no-dashboard"]
            + ["--log-dir", str(logs), "--hold-s", "0.5", "--heartbeat-timeout", "30"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=120,
            preexec_fn=_limit_file_size(limit),
        )
    finally:
        vehicle.kill()
        vehicle.wait(10)
    out = " ".join((r.stdout + r.stderr).split())
    assert r.returncode == 0, out
    assert "Traceback" not in out
    assert "the CSV log" in out and "the telemetry log" in out and "logging stopped there" in out
    summary = json.loads((logs / "summary.json").read_text())
    assert summary["reason"] == "completed" and summary["handover_acked"] is True
    health = summary["logs"]["health"]
    assert health["csv"]["errors"] >= 1 and health["csv"]["rows_dropped"] > 0 and health["tlog_errors"] >= 1
    assert (logs / "flight.csv").stat().st_size <= limit and (logs / "flight.tlog").stat().st_size <= limit
    assert health["csv"]["rows"] > 0 and _whole_rows(logs / "flight.csv") > 0


def _whole_rows(path: Path) -> int:
    """Rows of a log cut short by the disk: its whole lines (the last may be cut mid-row)."""
    text = path.read_text()
    lines = text.splitlines()
    whole = lines[:-1] if not text.endswith("\n") else lines
    return max(0, len(whole) - 2)  # the metadata line and the header
