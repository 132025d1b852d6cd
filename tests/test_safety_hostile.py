"""Hostile files for `report` and `identify` (issue 22 item 9): each was a traceback, a hang or unbounded memory;
each is now exit 2 naming the file and what is wrong, or a readable partial result. Small synthetic files only (a
2-3 GB file is sparse, made with ``os.truncate``)."""

from __future__ import annotations

import json
import math
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gameflight.errors import InputError
from gameflight.flight.loop import FLY_EXTRA_COLUMNS
from gameflight.logs import read_flight
from gameflight.services.report import build_report
from gameflight.sim.log import BASE_COLUMNS, LOG_MAGIC

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from support.ulog_writer import Topic, write_ulog  # noqa: E402

#: mathtext that matplotlib cannot parse: drawn as TeX it raised ValueError (ParseFatalException) from savefig
BAD_MATH = "$\\nope{$"


def _rows(n: int = 60) -> np.ndarray:
    t = np.arange(n) * 0.02
    cols = {c: np.zeros(n) for c in BASE_COLUMNS + FLY_EXTRA_COLUMNS}
    cols["t"] = t
    cols["t_mono"] = 100.0 + t
    cols["x"] = np.cos(t)
    cols["y"] = np.sin(t)
    cols["z"] = 1.0 + 0.1 * t
    cols["x_ref"], cols["y_ref"], cols["z_ref"] = cols["x"] + 0.01, cols["y"], cols["z"]
    cols["tau"] = np.full(n, 9.8)
    cols["thrust_norm"] = np.full(n, 0.5)
    cols["phase"] = np.ones(n)
    return np.column_stack([cols[c] for c in BASE_COLUMNS + FLY_EXTRA_COLUMNS])


def _csv(path: Path, rows: np.ndarray | None = None, meta: str = "{}", columns=BASE_COLUMNS + FLY_EXTRA_COLUMNS):
    rows = _rows() if rows is None else rows
    lines = [f"{LOG_MAGIC} {meta}", ",".join(columns)]
    lines += [",".join(repr(float(v)) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _fly_folder(tmp_path: Path, summary: object = None, name: str = "flight") -> Path:
    folder = tmp_path / name
    folder.mkdir()
    _csv(folder / "flight.csv")
    if summary is not None:
        (folder / "summary.json").write_text(json.dumps(summary))
    return folder


def _report_cli(target: Path, out: Path, timeout: float = 30.0, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gameflight.cli", "report", str(target), "--output", str(out)],
        capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env,
    )  # fmt: skip


# ------------------------------------------------------------------ $-math drawn literally


def test_math_in_a_file_name_a_statustext_and_the_summary_reason_is_drawn_literally(tmp_path):
    """A `$`-pair in a text from a file was parsed as TeX: ParseFatalException out of savefig, exit 1."""
    folder = _fly_folder(tmp_path, {"reason": BAD_MATH, "detail": BAD_MATH}, name=f"flight{BAD_MATH}")
    out = build_report(folder, tmp_path / "rep", html=True)
    rec = out.record
    assert f"end: {BAD_MATH}" in [f.label for f in rec.failsafes]  # the text is there, drawn as written
    assert set(out.figures) >= {"path", "timeline"}
    # a ULog's STATUSTEXT-like text line and a file name with math
    att = Topic("vehicle_attitude", [("float", "q", 4)], [(1_000_000 + i * 10_000, [1.0, 0, 0, 0]) for i in range(50)])
    ulg = write_ulog(tmp_path / f"log{BAD_MATH}.ulg", [att], start_us=1_000_000, text=[(1_200_000, 3, BAD_MATH)])
    build_report(ulg, tmp_path / "rep2", html=True)


def test_a_statustext_with_math_in_a_tlog_is_drawn_literally(tmp_path):
    from pymavlink.dialects.v20 import common as mav

    folder = _fly_folder(tmp_path, {"reason": "completed"})
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    t0_us = int(time.time() * 1e6)
    frames = []
    for i in range(60):  # the setpoints the CSV's commands were (align_tlog matches them), then a STATUSTEXT
        sp = mav.MAVLink_set_attitude_target_message(i, 1, 1, 7, [1, 0, 0, 0], 0.0, 0.0, 0.0, 0.5)
        frames.append(struct.pack(">Q", t0_us + i * 20_000) + sp.pack(link))
        hb = mav.MAVLink_heartbeat_message(2, 12, 129, 6 << 16, 4, 3)
        frames.append(struct.pack(">Q", t0_us + i * 20_000 + 1) + hb.pack(link))
    st = mav.MAVLink_statustext_message(2, BAD_MATH.encode())
    frames.append(struct.pack(">Q", t0_us + 30 * 20_000 + 5) + st.pack(link))
    (folder / "flight.tlog").write_bytes(b"".join(frames))
    out = build_report(folder, tmp_path / "rep")
    assert BAD_MATH in [f.label for f in out.record.failsafes], out.record.notes
    assert "timeline" in out.figures


# ------------------------------------------------------------------ content that is not what it should be


@pytest.mark.parametrize("meta", ["[1, 2]", "3", '"text"', "null"])
def test_a_csv_meta_line_that_is_not_a_mapping_is_named(tmp_path, meta):
    path = _csv(tmp_path / "log.csv", meta=meta)
    with pytest.raises(InputError, match=r"log\.csv: the metadata line is JSON \w+, not an object"):
        read_flight(path)


@pytest.mark.parametrize("summary", [[1, 2], 5, "completed"])
def test_a_summary_json_that_is_not_a_mapping_is_left_out_with_a_note(tmp_path, summary):
    """A partial result: the flight is read and drawn, the summary left out and said so."""
    folder = _fly_folder(tmp_path, summary)
    out = build_report(folder, tmp_path / "rep")
    assert any("summary.json is JSON" in n and "left out" in n for n in out.record.notes), out.record.notes


def test_a_summary_json_whose_fields_have_the_wrong_types_is_read(tmp_path):
    summary = {"reason": 3, "entry": 5, "loop": [1], "hover_estimate": "x", "handover_mode": 7, "flown_s": "soon"}
    out = build_report(_fly_folder(tmp_path, summary), tmp_path / "rep", html=True)
    assert "end: 3" in [f.label for f in out.record.failsafes]


def test_a_csv_with_no_rows_or_no_finite_time_is_named(tmp_path):
    empty = _csv(tmp_path / "empty.csv", rows=np.zeros((0, len(BASE_COLUMNS + FLY_EXTRA_COLUMNS))))
    with pytest.raises(InputError, match="empty.csv: the log has a header but no rows"):
        read_flight(empty)
    nan = _csv(tmp_path / "nan.csv", rows=np.full((20, len(BASE_COLUMNS + FLY_EXTRA_COLUMNS)), math.nan))
    with pytest.raises(InputError, match=r"nan.csv: no row has a finite time t \(all 20"):
        read_flight(nan)
    # all NaN but the time: read, and drawn (the figures say what is missing)
    rows = np.full((20, len(BASE_COLUMNS + FLY_EXTRA_COLUMNS)), math.nan)
    rows[:, 0] = np.arange(20) * 0.02
    rows[:, list(BASE_COLUMNS + FLY_EXTRA_COLUMNS).index("t_mono")] = np.arange(20) * 0.02
    build_report(_csv(tmp_path / "nan_but_t.csv", rows=rows), tmp_path / "rep")


def test_bytes_appended_to_a_tlog_are_skipped(tmp_path):
    """pymavlink's mmap reader (mavlink_connection's choice for a file) raised AttributeError on them."""
    from pymavlink.dialects.v20 import common as mav

    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    t0_us = 1_700_000_000_000_000
    frames = [
        struct.pack(">Q", t0_us + i * 20_000) + mav.MAVLink_heartbeat_message(2, 12, 129, 6 << 16, 4, 3).pack(link)
        for i in range(40)
    ]
    tlog = tmp_path / "flight.tlog"
    rng = np.random.default_rng(1)
    tlog.write_bytes(b"".join(frames) + rng.bytes(20_000))
    rec = read_flight(tlog)
    assert rec.source == "tlog" and rec.modes, rec.notes


def test_a_ulog_without_position_is_drawn_with_the_path_missing(tmp_path):
    """The path figure's "not in this log" text went to a 3-D axes' text(), which wants x, y, z: TypeError."""
    att = Topic("vehicle_attitude", [("float", "q", 4)], [(1_000_000 + i * 10_000, [1.0, 0, 0, 0]) for i in range(50)])
    ulg = write_ulog(tmp_path / "nopos.ulg", [att], start_us=1_000_000)
    out = build_report(ulg, tmp_path / "rep")
    assert out.record.position is None and "path" in out.figures
    assert any("no vehicle_local_position" in n for n in out.record.notes)


# ------------------------------------------------------------------ special files and sizes, before opening


@pytest.mark.parametrize("name", ["flight.csv", "flight.ulg", "flight.tlog"])
def test_a_fifo_log_is_refused_without_hanging(tmp_path, name):
    fifo = tmp_path / name
    os.mkfifo(fifo)
    t0 = time.monotonic()
    with pytest.raises(InputError, match=r"is a FIFO \(named pipe\), not a regular file"):
        read_flight(fifo)
    assert time.monotonic() - t0 < 5.0


def test_a_fifo_csv_on_the_cli_is_exit_2(tmp_path):
    """Before: `report fifo.csv` hung (> 120 s, killed)."""
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    r = _report_cli(fifo, tmp_path / "rep")
    assert r.returncode == 2 and "FIFO" in r.stderr and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("name, size, bound", [("big.csv", 2 << 30, 256_000_000), ("big.ulg", 3 << 30, 10**9)])
def test_a_sparse_giant_log_is_refused_before_reading(tmp_path, name, size, bound):
    """Before: a 2 GB CSV ran out of memory (8.8 GB resident after 25 s); a 3 GB ULog kept pyulog parsing."""
    path = tmp_path / name
    with open(path, "wb") as f:
        os.truncate(f.fileno(), size)
    t0 = time.monotonic()
    with pytest.raises(InputError, match=f"{size} bytes, more than the {bound} allowed"):
        read_flight(path)
    assert time.monotonic() - t0 < 5.0


def test_the_log_bound_is_lifted_by_the_environment(tmp_path):
    path = _csv(tmp_path / "log.csv")
    env = {**os.environ, "GAMEFLIGHT_MAX_LOG_BYTES": "1000"}
    r = _report_cli(path, tmp_path / "rep", env=env)
    assert r.returncode == 2 and "more than the 1000 allowed" in r.stderr and "GAMEFLIGHT_MAX_LOG_BYTES" in r.stderr
    env["GAMEFLIGHT_MAX_LOG_BYTES"] = str(10**9)
    r = _report_cli(path, tmp_path / "rep", env=env)
    assert r.returncode == 0, r.stderr


def test_a_tlog_path_with_bin_in_it_is_read_not_executed(tmp_path):
    """mavlink_connection executes a file whose path holds "/bin/" (mavchildexec); read_tlog reads it as a log."""
    folder = tmp_path / "bin"
    folder.mkdir()
    marker = tmp_path / "ran"
    tlog = folder / "x.tlog"
    tlog.write_text(f"#!/bin/sh\ntouch {marker}\n")
    tlog.chmod(0o755)
    with pytest.raises(InputError):
        read_flight(tlog)
    assert not marker.exists()


# ------------------------------------------------------------------ signing keys


@pytest.mark.parametrize("kind", ["device", "fifo", "directory", "big"])
def test_a_signing_key_that_is_not_a_small_regular_file_is_refused_unread(tmp_path, kind):
    """Before: `fly --signing-key /dev/zero` read until MemoryError; a FIFO hung the read."""
    from gameflight.link.connection import load_signing_key

    path = {"device": Path("/dev/zero"), "fifo": tmp_path / "key.fifo", "directory": tmp_path}.get(kind)
    if kind == "fifo":
        os.mkfifo(path)
    if kind == "big":
        path = tmp_path / "key"
        with open(path, "wb") as f:
            os.truncate(f.fileno(), 3 << 30)
    t0 = time.monotonic()
    with pytest.raises(InputError, match="signing key file .* (is not a regular file|more than 4096)"):
        load_signing_key(path)
    assert time.monotonic() - t0 < 2.0


def test_fly_with_dev_zero_as_signing_key_is_exit_2(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "gameflight.cli", "fly", str(ROOT / "missions" / "viviani_thrust.yaml"),
         "--connection", "udpin:127.0.0.1:0", "--signing-key", "/dev/zero", "--log-dir", str(tmp_path / "f")],
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip
    assert r.returncode == 2 and "/dev/zero is not a regular file" in r.stderr and "Traceback" not in r.stderr


def test_sitl_takes_its_key_from_a_file_or_the_environment_and_warns_when_it_is_on_the_command_line(
    tmp_path, monkeypatch
):
    from gameflight.link.connection import signing_key_from_passphrase
    from gameflight.services.serve import key_on_command_line, parse_signing_key

    hex_key = "01" * 32
    key_file = tmp_path / "key"
    key_file.write_text(hex_key + "\n")
    monkeypatch.setenv("GF_TEST_KEY", hex_key)
    assert parse_signing_key(str(key_file)) == parse_signing_key("env:GF_TEST_KEY") == bytes.fromhex(hex_key)
    monkeypatch.setenv("GF_TEST_PASS", "correct horse")
    assert parse_signing_key("env:GF_TEST_PASS") == signing_key_from_passphrase("correct horse")
    with pytest.raises(InputError, match="'GF_TEST_UNSET' is not set"):
        parse_signing_key("env:GF_TEST_UNSET")
    with pytest.raises(InputError, match="not a regular file"):  # before: taken as the passphrase "/dev/zero"
        parse_signing_key("/dev/zero")
    assert key_on_command_line(hex_key) and key_on_command_line("a passphrase")
    assert not key_on_command_line(str(key_file)) and not key_on_command_line("env:GF_TEST_KEY")
    # the command line: the warning, and the key kept working
    mission = str(ROOT / "missions" / "viviani_thrust.yaml")
    cmd = [sys.executable, "-m", "gameflight.cli", "sitl", mission, "--mavlink", "udpout:127.0.0.1:9"]
    cmd += ["--signing-state", "none", "--duration", "0.2", "--signing-key"]
    shown = subprocess.run(cmd + [hex_key], capture_output=True, text=True, timeout=60, cwd=ROOT)
    hidden = subprocess.run(cmd + ["env:GF_TEST_KEY"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert shown.returncode == 0 and "visible" not in shown.stdout, shown.stderr
    assert "every user of this machine can read in ps" in shown.stderr
    assert hidden.returncode == 0 and "warning" not in hidden.stderr, hidden.stderr


# ------------------------------------------------------------------ campaign files


def test_a_batch_size_that_would_not_fit_in_memory_is_refused_naming_it(tmp_path):
    """Before: `batch_size: 100000` was valid and ran out of memory at 3.5 GB."""
    from gameflight.config.campaign import MAX_BATCH_SIZE, load_campaign
    from support.campaign_files import write_campaign

    with pytest.raises(InputError, match=r"batch_size.*1000"):
        load_campaign(write_campaign(tmp_path, batch_size=100_000))
    assert load_campaign(write_campaign(tmp_path, batch_size=MAX_BATCH_SIZE, name="ok")).batch_size == 1000


def test_a_normal_whose_mass_lies_outside_its_bounds_is_refused_naming_the_field(tmp_path):
    """Before: N(0.5, 0.01^2) clipped to [-0.15, 0.15] drew 0.15 every time, silently."""
    from gameflight.config.campaign import NormalSpec, load_campaign
    from support.campaign_files import UNCERTAIN, write_campaign

    bad = dict(UNCERTAIN, hover_throttle_error={"kind": "normal", "mean": 0.5, "std": 0.01, "low": -0.15, "high": 0.15})
    with pytest.raises(
        InputError, match=r"hover_throttle_error: .*only 1.12e-268 of N\(0.5, 0.01\^2\) lies in \[-0.15, 0.15\]"
    ):
        load_campaign(write_campaign(tmp_path, uncertain=bad))
    # the bound: at least half the mass inside (a half-normal, low at the mean, is the edge and flies)
    edge = NormalSpec(kind="normal", mean=0.0, std=1.0, low=0.0)
    assert edge.mass_inside() == pytest.approx(0.5, abs=1e-15)
    assert NormalSpec(kind="normal", mean=0.0, std=1.0, low=-1.0, high=1.0).mass_inside() == pytest.approx(
        math.erf(1 / math.sqrt(2)), rel=1e-12
    )
    with pytest.raises(ValueError, match="clipped to a bound"):
        NormalSpec(kind="normal", mean=0.0, std=1.0, low=0.01)


def test_resume_refuses_duplicated_rows_and_a_bad_cell_naming_the_line(tmp_path):
    """Before: a flights.csv whose rows were doubled was resumed as 12 flights of 6 worlds; a cell "abc" raised
    ValueError out of parse_row."""
    from gameflight.services.campaign import run_campaign
    from support.campaign_files import write_campaign

    path = write_campaign(tmp_path, flights=2, controllers=("game",), batch_size=2)
    out = tmp_path / "out"
    run_campaign(path, output=out, workers=1, figures=False)
    csv_path = out / "flights.csv"
    whole = csv_path.read_text()
    header, *rows = whole.splitlines()
    csv_path.write_text("\n".join([header, *rows, *rows]) + "\n")
    with pytest.raises(InputError, match=r"flights.csv line 4: mission short, controller game, flight 0 is already"):
        run_campaign(path, output=out, workers=1, resume=True, figures=False)
    cells = rows[1].split(",")
    index = header.split(",").index("rms_error_m")
    cells[index] = "abc"
    csv_path.write_text("\n".join([header, rows[0], ",".join(cells)]) + "\n")
    with pytest.raises(InputError, match=r"flights.csv line 3: column rms_error_m: 'abc' is not a number"):
        run_campaign(path, output=out, workers=1, resume=True, figures=False)
    csv_path.write_text(whole)
    assert run_campaign(path, output=out, workers=1, resume=True, figures=False).skipped == 2


# ------------------------------------------------------------------ a pose sender whose clock went back


def _udp_source():
    from gameflight.pose.gate import PoseGate
    from gameflight.pose.udp import UdpPoseSource

    return UdpPoseSource("127.0.0.1", 0, gate=PoseGate())


def _packet(seq: int, t_s: float, p=(0.0, 0.0, 1.0)) -> bytes:
    from gameflight.link.pose_wire import pack_pose_packet

    return pack_pose_packet(seq, int(round(t_s * 1e6)), p, (1.0, 0.0, 0.0, 0.0))


def test_a_pose_sender_whose_clock_resets_is_re_anchored_on_a_simulated_clock():
    """A mocap server restarted: stamps from 1000 s back to 0 s. Before: 480 of 480 later poses dropped as out of
    order (then the pose timeout). Now the third packet in a row on the new clock re-anchors."""
    src = _udp_source()
    try:
        now = 50.0  # our (simulated) monotonic clock, s
        for k in range(100):
            assert src.accept(_packet(k, 1000.0 + 0.02 * k), now + 0.02 * k) is not None
        now += 2.0
        accepted = [src.accept(_packet(100 + k, 0.02 * k), now + 0.02 * k) is not None for k in range(480)]
        assert accepted[:2] == [False, False] and all(accepted[2:]), accepted[:5]
        assert src.clock.resets == 1 and src.stats.dropped == {"out of order": 2}
        assert np.isfinite(src.latest.v).all() and src.latest.t_source == pytest.approx(0.02 * 479)
        # a reordered datagram (20 ms old) and a lone replay of the old clock are still dropped, no reset
        t_last = src.latest.t_source
        assert src.accept(_packet(900, t_last - 0.02), now + 10.0) is None
        assert src.accept(_packet(901, 1005.0), now + 10.0) is None  # forward: the gate's clock jump
        for k in range(10):  # random stamps far back that never agree with each other never reset it
            assert src.accept(_packet(902 + k, 0.5 + 7.0 * (k % 2)), now + 10.0 + 0.02 * k) is None
        assert src.clock.resets == 1
    finally:
        src.sock.close()


def test_an_autopilot_reboot_in_the_mavlink_pose_stream_is_re_anchored():
    from pymavlink.dialects.v20 import common as mav

    from gameflight.pose.gate import PoseGate
    from gameflight.pose.mavlink import MavlinkPoseSource

    src = MavlinkPoseSource("local_position", gate=PoseGate())
    q = mav.MAVLink_attitude_quaternion_message(0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    src.feed(q, 0.0)
    for k in range(50):
        pos = mav.MAVLink_local_position_ned_message(600_000 + 20 * k, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0)
        assert src.feed(pos, 1.0 + 0.02 * k) is not None
    got = []
    for k in range(100):  # rebooted: time_boot_ms from 0
        pos = mav.MAVLink_local_position_ned_message(20 * k, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0)
        got.append(src.feed(pos, 3.0 + 0.02 * k) is not None)
    assert got[:2] == [False, False] and all(got[2:]) and src.clock.resets == 1


# ------------------------------------------------------------------ campaign --scheduler at something that is not Dask


def _tcp_server(reply: bytes | None):
    """A loopback TCP server that sends ``reply`` on each connection (None: nothing) and keeps it open."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    conns = []

    def serve():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            conns.append(conn)
            if reply is not None:
                try:
                    conn.sendall(reply)
                except OSError:
                    pass

    threading.Thread(target=serve, daemon=True).start()
    return srv, conns


@pytest.mark.parametrize(
    "reply, said",
    [
        (None, "sent no Dask handshake within 0.5 s"),  # before: hung past 200 s
        (b"HTTP/1.1 200 OK\r\nContent-Length: 5\r\n\r\nhello", "not a Dask scheduler's handshake"),  # before: 3 EiB
        (struct.pack("<Q", 58), "did not complete its handshake within 0.5 s"),  # a plausible start, then silence
    ],
)
def test_a_scheduler_that_is_not_dask_is_a_link_error_within_the_timeout(tmp_path, reply, said):
    pytest.importorskip("distributed")
    from gameflight.errors import LinkError
    from gameflight.services.campaign import run_campaign
    from support.campaign_files import write_campaign

    srv, conns = _tcp_server(reply)
    try:
        path = write_campaign(tmp_path, flights=2, controllers=("game",))
        host, port = srv.getsockname()
        t0 = time.monotonic()
        with pytest.raises(LinkError, match=said):
            run_campaign(path, output=tmp_path / "out", scheduler=f"tcp://{host}:{port}", connect_timeout_s=0.5)
        assert time.monotonic() - t0 < 5.0
        assert not (tmp_path / "out").exists()
    finally:
        srv.close()
        for c in conns:
            c.close()
