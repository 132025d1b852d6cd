"""Schedules from files are bounded before loading and checked against their mission (issue 11, item 5).

Loading (gameflight.core.schedule.Schedule.load): a zip bomb, a header that
declares 1e10 floats, 0-d or 2-D ``t``, a JSON-list meta, non-finite values,
a FIFO: each a ScheduleError (an InputError, exit 2) naming the file and the
fault, refused before the data is read. Matching (gameflight.config.
schedule_check.check_schedule_for): a missing or empty mission hash, another
vehicle, x_nom + 200 m, K x 1e6, a 1e7 s horizon: each refused with its message.
"""

from __future__ import annotations

import io
import json
import os
import struct
import time
import tracemalloc
import zipfile
import zlib
from dataclasses import replace

import numpy as np
import pytest
from numpy.lib import format as npy

from conftest import ROOT, run_gameflight
from gameflight.config.mission import MAX_SCHEDULE_SAMPLES, load_mission
from gameflight.config.schedule_check import MAX_GAIN_ABS, check_schedule_for
from gameflight.core.schedule import MAX_FILE_BYTES, MAX_SAMPLES, Schedule
from gameflight.errors import InputError, ScheduleError
from gameflight.planner import plan, plan_reference

MISSION = ROOT / "missions" / "viviani.yaml"


@pytest.fixture(scope="module")
def mission():
    return load_mission(MISSION)


@pytest.fixture(scope="module")
def genuine(mission):
    return plan(mission)


def _with(s: Schedule, **changes) -> Schedule:
    """A copy of a schedule with some arrays or meta entries replaced (the dataclass is frozen)."""
    meta = dict(s.meta)
    meta.update(changes.pop("meta", {}))
    for key in changes.pop("drop", ()):
        meta.pop(key, None)
    return replace(s, meta=meta, **changes)


def _npy(arr=None, *, shape=None, descr="<f8", data=b"") -> bytes:
    """An .npy member: a real array, or a bare header declaring ``shape`` followed by ``data``."""
    buf = io.BytesIO()
    if arr is not None:
        npy.write_array(buf, np.asanyarray(arr), allow_pickle=False)
        return buf.getvalue()
    npy.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue() + data


def _members(s: Schedule) -> dict[str, bytes]:
    return {
        "t.npy": _npy(s.t),
        "K.npy": _npy(s.K),
        "x_nom.npy": _npy(s.x_nom),
        "u_nom.npy": _npy(s.u_nom),
        "meta.npy": _npy(np.array(json.dumps(s.meta, sort_keys=True))),
    }


def _zip(path, members: dict[str, bytes]):
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def _refused(path, *fragments: str) -> ScheduleError:
    t0 = time.perf_counter()
    with pytest.raises(ScheduleError) as info:
        Schedule.load(path)
    assert time.perf_counter() - t0 < 2.0
    msg = str(info.value)
    assert isinstance(info.value, InputError) and info.value.exit_code == 2
    assert str(path) in msg, msg
    for f in fragments:
        assert f in msg, msg
    return info.value


# ----------------------------------------------------------------------------- the zip bomb
def _deflated_zeros(head: bytes, n_zero: int) -> bytes:
    """A raw deflate stream of ``head`` + ``n_zero`` zero bytes, from one repeated full-flush block (fast)."""
    chunk = 1 << 24
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    out = [c.compress(head) + c.flush(zlib.Z_FULL_FLUSH)]
    block = c.compress(bytes(chunk)) + c.flush(zlib.Z_FULL_FLUSH)
    reps, rest = divmod(n_zero, chunk)
    out.append(block * reps)
    out.append(c.compress(bytes(rest)) + c.flush(zlib.Z_FINISH))
    return b"".join(out)


def _zip_raw(path, entries: list[tuple[str, int, bytes, int, int]]):
    """A zip written by hand: (name, method, bytes on disk, uncompressed size, crc) per member."""
    body, central = bytearray(), bytearray()
    for name, method, data, size, crc in entries:
        nb = name.encode()
        offset = len(body)
        body += (
            struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, method, 0, 0x21, crc, len(data), size, len(nb), 0)
            + nb
            + data
        )
        central += (
            struct.pack(
                "<IHHHHHHIIIHHHHHII",
                0x02014B50,
                20,
                20,
                0,
                method,
                0,
                0x21,
                crc,
                len(data),
                size,
                len(nb),
                0,
                0,
                0,
                0,
                0,
                offset,
            )
            + nb
        )
    eocd = struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(entries), len(entries), len(central), len(body), 0)
    path.write_bytes(bytes(body + central + eocd))
    return path


@pytest.fixture(scope="module")
def bomb(tmp_path_factory, genuine):
    """A few MB whose K.npy expands to 3.85 GB (the issue's bomb loaded to 3.85 GB).

    The CRC is left 0: zipfile checks it only after a member has been decompressed completely,
    which is exactly what the loader must never start.
    """
    n_bomb = 3_850_000_000 // (4 * 10 * 8)
    head = _npy(shape=(n_bomb, 4, 10))
    data = _deflated_zeros(head, n_bomb * 4 * 10 * 8)
    entries = [(name, 0, raw, len(raw), zlib.crc32(raw)) for name, raw in _members(genuine).items() if name != "K.npy"]
    entries.append(("K.npy", 8, data, len(head) + n_bomb * 320, 0))
    return _zip_raw(tmp_path_factory.mktemp("bomb") / "bomb.npz", entries)


def test_zip_bomb_is_refused_from_the_zip_directory_before_decompressing(bomb):
    """Refused fast (under 2 s) and with no memory to speak of."""
    path = bomb
    assert path.stat().st_size < 16_000_000
    tracemalloc.start()
    try:
        _refused(path, "member K.npy expands to 3850000", "refused before decompressing")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 5_000_000  # bytes: nothing near 3.85 GB was allocated (numpy reports to tracemalloc)


def test_a_lying_directory_size_is_caught_by_the_npy_header(tmp_path, genuine):
    """The directory says a small size but the member's header declares far more: the size check still refuses."""
    members = _members(genuine)
    members["K.npy"] = _npy(shape=(len(genuine), 4, 10), data=b"\0" * 64)
    _refused(_zip(tmp_path / "short.npz", members), "member K.npy is", "its header declares <f8")


def test_header_declaring_1e10_floats_is_refused_without_allocating(tmp_path, genuine):
    members = _members(genuine)
    members["t.npy"] = _npy(shape=(10_000_000_000,), data=b"\0" * 16)
    _refused(_zip(tmp_path / "huge_t.npz", members), "t declares 10000000000 samples", f"2 to {MAX_SAMPLES}")
    members = _members(genuine)
    members["x_nom.npy"] = _npy(shape=(1_000_000_000, 10), data=b"\0" * 16)
    _refused(_zip(tmp_path / "huge_x.npz", members), "x_nom must have shape (N, 10)", "(1000000000, 10)")


@pytest.mark.parametrize("t,shape", [(np.array(1.0), "()"), (np.zeros((3201, 2)), "(3201, 2)")])
def test_t_that_is_not_one_dimensional_is_refused(tmp_path, genuine, t, shape):
    members = _members(genuine)
    members["t.npy"] = _npy(t)
    _refused(_zip(tmp_path / "t.npz", members), "t must be 1-D (N,)", shape)


def test_json_list_meta_is_refused(tmp_path, genuine):
    members = _members(genuine)
    members["meta.npy"] = _npy(np.array(json.dumps([1, 2, 3])))
    _refused(_zip(tmp_path / "list.npz", members), "meta must be a JSON object, got a JSON list")
    members["meta.npy"] = _npy(np.array("[" * 200_000))
    _refused(_zip(tmp_path / "deep.npz", members), "meta")
    members["meta.npy"] = _npy(np.array(3.0))
    _refused(_zip(tmp_path / "num.npz", members), "meta must be a 0-d unicode array")


def test_non_finite_and_wrong_dtype_members_are_refused(tmp_path, genuine):
    k = genuine.K.copy()
    k[100, 0, 0] = np.nan
    members = _members(genuine)
    members["K.npy"] = _npy(k)
    _refused(_zip(tmp_path / "nan.npz", members), "schedule array K holds NaN or Inf")
    members = _members(genuine)
    members["u_nom.npy"] = _npy(genuine.u_nom.astype(np.float32))
    _refused(_zip(tmp_path / "f32.npz", members), "u_nom must be float64", "<f4")


def test_special_files_are_refused_without_hanging(tmp_path):
    fifo = tmp_path / "fifo.npz"
    os.mkfifo(fifo)
    _refused(fifo, "not a regular file")
    _refused(tmp_path, "")  # a directory
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04 not a zip")
    _refused(tmp_path / "junk.npz", "cannot read the schedule")


def test_genuine_schedule_round_trips_and_limits_agree(tmp_path, genuine):
    path = genuine.save(tmp_path / "ok.npz")
    back = Schedule.load(path)
    assert np.array_equal(back.K, genuine.K) and back.meta == json.loads(json.dumps(genuine.meta, sort_keys=True))
    assert MAX_SAMPLES == MAX_SCHEDULE_SAMPLES  # core repeats config's number (core cannot import config)
    assert MAX_FILE_BYTES > 1.2e9  # the largest legal schedule (2e6 samples, 16-column K) still fits
    with pytest.raises(ScheduleError, match="more than the 1000000"):
        _with(genuine, meta={"note": "x" * 1_000_001}).save(tmp_path / "big_meta.npz")


@pytest.mark.parametrize("case", ["bomb", "list_meta"])
def test_sitl_refuses_a_zip_bomb_and_a_list_meta_with_exit_2(tmp_path, genuine, bomb, case):
    if case == "bomb":
        path, text = bomb, "expands to 3850000"
    else:
        members = _members(genuine)
        members["meta.npy"] = _npy(np.array("[]"))
        path, text = _zip(tmp_path / "list.npz", members), "meta must be a JSON object"
    t0 = time.monotonic()
    res = run_gameflight("sitl", MISSION, "--schedule", path, "--json", timeout=60)
    assert res.returncode == 2 and "Traceback" not in res.stderr + res.stdout, res.stderr
    assert text in " ".join(res.stderr.split()), res.stderr  # the console wraps long lines
    assert time.monotonic() - t0 < 30


# ----------------------------------------------------------------------------- check_schedule_for
def _mismatch(schedule, mission, *fragments, force_ok=True):
    with pytest.raises(InputError) as info:
        check_schedule_for(schedule, mission)
    msg = str(info.value)
    assert info.value.exit_code == 2
    for f in fragments:
        assert f in msg, msg
    if force_ok:
        assert "give --force-schedule to fly it anyway" in msg
        check_schedule_for(schedule, mission, force=True)
    else:
        assert "--force-schedule does not override" in msg
        with pytest.raises(InputError):
            check_schedule_for(schedule, mission, force=True)


def test_genuine_schedule_is_accepted(mission, genuine, tmp_path):
    check_schedule_for(genuine, mission)
    check_schedule_for(Schedule.load(genuine.save(tmp_path / "g.npz")), mission)


@pytest.mark.parametrize("hash_", [None, ""])
def test_missing_or_empty_hash_is_refused_unless_forced(mission, genuine, hash_):
    s = _with(genuine, drop=["mission_sha256"]) if hash_ is None else _with(genuine, meta={"mission_sha256": hash_})
    _mismatch(s, mission, "carries no mission hash", f"is {hash_!r}")


def test_plan_reference_schedule_carries_no_hash_and_is_refused(mission):
    s, _ = plan_reference(
        mission.build_reference(),
        alpha=mission.game.alpha,
        beta=mission.game.beta,
        rate_hz=mission.rate_hz,
        g=mission.g,
    )
    _mismatch(s, mission, "carries no mission hash", "plan_reference writes none")


def test_other_mission_version_and_vehicle_are_refused(mission, genuine):
    _mismatch(
        _with(genuine, meta={"mission_sha256": "ab" * 32}), mission, "planned for another version of mission 'viviani"
    )
    _mismatch(
        _with(genuine, meta={"vehicle": "x500"}), mission, "planned for vehicle 'x500', the mission flies 'quad_690g'"
    )


def test_nominal_200_m_away_is_refused(mission, genuine):
    x = genuine.x_nom.copy()
    x[:, 0] += 200.0
    _mismatch(_with(genuine, x_nom=x), mission, "nominal position x =", "outside the mission reference's box")


def test_gains_times_1e6_are_refused_even_forced(mission, genuine):
    _mismatch(_with(genuine, K=genuine.K * 1e6), mission, "gain |K| = 3.19e+07", "above the 100000", force_ok=False)


def test_1e7_s_horizon_is_refused(mission, genuine):
    n = len(genuine)
    t = np.linspace(0.0, 1e7, n)
    _mismatch(_with(genuine, t=t), mission, "horizon of 1e+07 s, the mission's is 16 s")


def test_rate_and_sample_count_mismatches_are_refused(mission, genuine):
    _mismatch(_with(genuine, meta={"rate_hz": 100.0}), mission, "says rate_hz 100.0, the mission's is 200 Hz")
    n = len(genuine) - 1  # the same horizon within one sample, on a coarser grid
    s = _with(
        genuine, t=np.linspace(0, genuine.horizon, n), K=genuine.K[:n], x_nom=genuine.x_nom[:n], u_nom=genuine.u_nom[:n]
    )
    _mismatch(s, mission, "is sampled at")


def test_nominal_command_outside_the_vehicle_limits_is_refused_even_forced(mission, genuine):
    u = genuine.u_nom.copy()
    u[50, 0] = 100.0  # m/s^2: far above the thrust band
    _mismatch(_with(genuine, u_nom=u), mission, "nominal thrust 100 m/s^2", "thrust band", force_ok=False)
    u = genuine.u_nom.copy()
    u[50, 3] = -50.0
    _mismatch(_with(genuine, u_nom=u), mission, "nominal body rate z = -50 rad/s", "limit 2 rad/s", force_ok=False)


def test_gain_bound_is_about_100x_the_planners_gain_at_alpha_1e_6(mission, genuine):
    """MAX_GAIN_ABS justified: the planner's own largest gain for alpha = 1e-6 (1000x tighter than the paper's 1e-3)."""
    s, summary = plan_reference(
        mission.build_reference(), alpha=1e-6, beta=float("inf"), rate_hz=mission.rate_hz, g=mission.g
    )
    k_max = float(np.abs(s.K).max())
    assert 1.0e3 < k_max < 1.1e3, k_max  # ~ 1/sqrt(alpha), the LQR scaling with unit weights
    assert 90 * k_max < MAX_GAIN_ABS < 110 * k_max
    assert float(np.abs(genuine.K).max()) < MAX_GAIN_ABS / 1000


def test_a_hashless_schedule_is_refused_by_the_sitl_and_fly_commands(tmp_path, mission, genuine):
    """Issue 11 item 5 through the real CLI: before, ``sitl --schedule`` of a schedule without ``mission_sha256``
    flew it (244 m from the mission's curve for another mission's schedule) and exited 0; ``fly`` did too."""
    path = _with(genuine, drop=["mission_sha256"]).save(tmp_path / "hashless.npz")
    res = run_gameflight("sitl", MISSION, "--schedule", path, "--json", timeout=120)
    assert res.returncode == 2 and "Traceback" not in res.stderr + res.stdout, res.stderr
    assert "carries no mission hash" in " ".join(res.stderr.split()), res.stderr
    fly = run_gameflight(
        "fly", MISSION, "--schedule", path, "--connection", "udpin:127.0.0.1:0", "--no-dashboard", timeout=120
    )
    assert fly.returncode == 2 and "carries no mission hash" in " ".join(fly.stderr.split()), fly.stderr + fly.stdout
    forced = run_gameflight("sitl", MISSION, "--schedule", path, "--force-schedule", "--json", timeout=120)
    assert forced.returncode == 0, forced.stderr  # the user's explicit choice
