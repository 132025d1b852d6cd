"""Property-based mission files: every input plans or is refused with exit 2 naming its field.

Hypothesis builds a mission (a random valid one: viviani, circle, figure eight,
hover, line or waypoints, random game parameters, rate and horizon), then
applies at most one fault to it: a required key dropped, an unknown key
added, a value of the wrong type, alpha or beta zero, negative, NaN or
infinite, a NaN or huge number in a path field, waypoint times out of order,
an unknown vehicle file, a non-UTF-8 byte, a YAML bomb, a truncated file.

The oracle is independent of the loader: the fault that was injected says
which field must be named. The invariant for every input, through the
library on many and through the real ``gameflight plan`` process on a
sample: either a schedule is written that loads back with the horizon and
rate asked, or an :class:`~gameflight.errors.InputError` (exit 2) names the
field, with no traceback and no file (complete or partial) at the output path.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import ROOT, gameflight_cmd, run_gameflight
from gameflight.core.schedule import Schedule
from gameflight.errors import InputError, MissionError

# not ``realtime``: ``gameflight plan`` as a process and the library in this one, no socket and no wall-clock bound
# (a kill that lands late under load still finds the schedule absent or whole), so they balance on any worker

VEHICLE = (ROOT / "configs" / "vehicles" / "quad_690g.yaml").as_posix()

# ----------------------------------------------------------------------------- valid missions
coord = st.floats(-3.0, 3.0, allow_nan=False)
height = st.floats(0.5, 3.0, allow_nan=False)
vec3 = st.tuples(coord, coord, height).map(list)


@st.composite
def waypoints(draw):
    n = draw(st.integers(2, 4))
    gaps = draw(st.lists(st.floats(1.0, 4.0), min_size=n - 1, max_size=n - 1))
    times = [0.0] + list(np.cumsum(gaps))
    return [{"t": float(round(t, 3)), "position": draw(vec3)} for t in times]


paths = st.one_of(
    st.fixed_dictionaries(
        {"kind": st.just("viviani"), "a": st.floats(0.2, 1.5), "z0": height, "period_s": st.floats(10.0, 30.0)}
    ),
    st.fixed_dictionaries(
        {"kind": st.just("circle"), "center": vec3, "radius_m": st.floats(0.1, 2.0), "period_s": st.floats(4.0, 20.0)}
    ),
    st.fixed_dictionaries(
        {
            "kind": st.just("figure_eight"),
            "center": vec3,
            "size_x_m": st.floats(0.2, 2.0),
            "size_y_m": st.floats(0.2, 2.0),
            "period_s": st.floats(6.0, 20.0),
        }
    ),
    st.fixed_dictionaries({"kind": st.just("hover"), "position": vec3, "duration_s": st.floats(0.5, 4.0)}),
    st.fixed_dictionaries({"kind": st.just("line"), "start": vec3, "end": vec3, "duration_s": st.floats(1.0, 5.0)}),
    st.fixed_dictionaries({"kind": st.just("waypoints"), "waypoints": waypoints()}),
)


@st.composite
def missions(draw):
    alpha = draw(st.floats(1e-3, 1.0))
    beta = draw(st.one_of(st.just(math.inf), st.floats(1e-3, 10.0)))
    m = {
        "version": 1,
        "name": draw(st.text("abcdefgh_-0123456789", min_size=1, max_size=12)),
        "reference": draw(paths),
        "game": {"alpha": alpha, "beta": beta},
        "rate_hz": draw(st.sampled_from([10.0, 25.0, 50.0, 100.0])),
        "vehicle": VEHICLE,
    }
    if draw(st.booleans()):
        m["horizon_s"] = draw(st.floats(0.5, 4.0))
    if draw(st.booleans()):
        m["yaw"] = {"kind": "constant", "yaw_deg": draw(st.floats(-180.0, 180.0))}
    return m


# ----------------------------------------------------------------------------- faults
BAD_TYPES = ["fast", [1, 2], {"x": 1}]
BAD_POSITIVE = [0.0, -1.0, -1e-9, math.nan, -math.inf]
#: required keys and the field path the loader must name when one is missing
REQUIRED = [("version",), ("name",), ("reference",), ("game",), ("game", "alpha"), ("vehicle",), ("reference", "kind")]


def _get(d, path):
    for k in path:
        d = d[k]
    return d


def _set(d, path, value):
    _get(d, path[:-1])[path[-1]] = value


def _path_text(path) -> str:
    out = ""
    for k in path:
        out += f"[{k}]" if isinstance(k, int) else (f".{k}" if out else str(k))
    return out


def _number_fields(m) -> list[tuple]:
    """Paths of the float fields of the reference (vectors by component)."""
    ref = m["reference"]
    out = []
    for k, v in ref.items():
        if isinstance(v, float):
            out.append(("reference", k))
        elif isinstance(v, list) and v and isinstance(v[0], float):
            out += [("reference", k, i) for i in range(len(v))]
    if ref["kind"] == "waypoints":
        out += [("reference", "waypoints", i, "position", j) for i in range(len(ref["waypoints"])) for j in range(3)]
    return out


@st.composite
def faulty(draw):
    """(mission dict or raw bytes, expected field path or None, text expected in the message or None)."""
    m = draw(missions())
    kind = draw(
        st.sampled_from(
            [
                "none",
                "drop",
                "extra",
                "type",
                "alpha",
                "beta",
                "nan_field",
                "huge_field",
                "rate",
                "order",
                "vehicle",
                "bytes",
            ]
        )
    )
    if kind == "none":
        return m, None, None, kind
    if kind == "drop":
        path = draw(st.sampled_from(REQUIRED))
        _get(m, path[:-1]).pop(path[-1])
        return m, _path_text(path), "missing" if path != ("reference", "kind") else None, kind
    if kind == "extra":
        parent = draw(st.sampled_from([(), ("game",), ("reference",)]))
        key = draw(st.sampled_from(["colour", "alpah", "Period_s", "x"]))
        _get(m, parent)[key] = 1.0
        return m, _path_text(parent + (key,)), "unknown key", kind
    if kind == "type":
        path = draw(
            st.sampled_from(
                [("game", "alpha"), ("game", "beta"), ("rate_hz",), ("version",), ("name",)] + _number_fields(m)[:3]
            )
        )
        bad = draw(st.sampled_from(BAD_TYPES if path != ("name",) else [[1, 2], {"x": 1}]))
        _set(m, path, bad)
        return m, _path_text(path), None, kind
    if kind in ("alpha", "beta"):
        _set(m, ("game", kind), draw(st.sampled_from(BAD_POSITIVE)))
        return m, f"game.{kind}", None, kind
    if kind == "nan_field":
        path = draw(st.sampled_from(_number_fields(m)))
        _set(m, path, draw(st.sampled_from([math.nan, math.inf, -math.inf])))
        return m, _path_text(path), None, kind
    if kind == "huge_field":  # finite but absurd: plans, or is refused as infeasible / too long (exit 2)
        path = draw(st.sampled_from(_number_fields(m)))
        _set(m, path, draw(st.sampled_from([1e6, 1e12, 1e300, -1e300])))
        return m, None, None, kind
    if kind == "rate":
        m["rate_hz"] = draw(st.sampled_from([0.0, 5.0, 1e6, math.nan, -200.0]))
        return m, "rate_hz", None, kind
    if kind == "order":
        wps = draw(waypoints())
        i = draw(st.integers(1, len(wps) - 1))
        wps[i]["t"] = wps[i - 1]["t"] - draw(st.sampled_from([0.0, 0.5, 3.0]))
        if wps[i]["t"] < 0:
            wps[i]["t"] = wps[i - 1]["t"]
        m["reference"] = {"kind": "waypoints", "waypoints": wps}
        return m, "reference.waypoints", "strictly increasing", kind
    if kind == "vehicle":
        m["vehicle"] = draw(st.sampled_from(["no_such_vehicle", "missing.yaml", "/nonexistent/v.yaml"]))
        return m, "vehicle", "not found", kind
    # raw bytes: non-UTF-8, a YAML bomb, a truncated file
    text = yaml.safe_dump(m, sort_keys=False).encode()
    how = draw(st.sampled_from(["latin1", "bomb", "truncate"]))
    if how == "latin1":
        at = draw(st.integers(0, len(text)))
        return text[:at] + draw(st.sampled_from([b"\xe9", b"\xff\xfe", b"\x80"])) + text[at:], None, "not UTF-8", kind
    if how == "bomb":
        bomb = b"a: &a [x, x, x, x, x, x, x, x, x]\n"
        for prev, cur in zip("abcdefgh", "bcdefghi"):
            bomb += (
                f"{cur}: &{cur} [*{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}]\n"
            ).encode()
        return bomb + text, None, "YAML bomb", kind
    return text[: draw(st.integers(0, len(text) - 1))], None, None, kind


def _write(folder: Path, content) -> Path:
    path = folder / "m.yaml"
    path.write_bytes(content if isinstance(content, bytes) else yaml.safe_dump(content, sort_keys=False).encode())
    return path


def _named(exc: InputError, field: str) -> bool:
    if isinstance(exc, MissionError) and any(
        p.path == field or p.path.startswith(field + ".") or p.path.startswith(field + "[") for p in exc.problems
    ):
        return True
    return field in str(exc)


# ----------------------------------------------------------------------------- the library on many inputs
@settings(
    max_examples=int(os.environ.get("GF_MISSION_EXAMPLES", "150")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(faulty())
def test_library_plans_or_names_the_field(case):
    from gameflight.config.mission import load_mission
    from gameflight.planner import plan

    content, field, text, kind = case
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        mission_path = _write(folder, content)
        out = folder / "out.npz"
        try:
            with np.errstate(all="ignore"):
                sched = plan(load_mission(mission_path))
            sched.save(out)
        except InputError as exc:
            assert str(exc).strip(), "an empty message"
            if field is not None:
                assert _named(exc, field), f"{kind}: {field!r} not named in: {exc}"
            if text is not None:
                assert text in str(exc), f"{kind}: {text!r} not in: {exc}"
            assert sorted(p.name for p in folder.iterdir()) == ["m.yaml"]
            return
        # it planned: the fault (if any) was harmless, and the schedule is whole
        assert field is None and text is None, f"{kind}: planned although {field or text} is wrong"
        back = Schedule.load(out)
        assert back.rate_hz == pytest.approx(load_mission(mission_path).rate_hz, rel=1e-9)
        assert np.all(np.isfinite(back.K)) and len(back) >= 2


# ----------------------------------------------------------------------------- the real CLI on a sample
@settings(
    max_examples=6,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(faulty())
def test_cli_plan_exit_0_or_2_without_traceback(case):
    content, field, text, kind = case
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        mission_path = _write(folder, content)
        out = folder / "out.npz"
        res = run_gameflight("plan", mission_path, "-o", out, "--json", timeout=60)
        both = res.stdout + res.stderr
        assert "Traceback" not in both, both
        assert res.returncode in (0, 2), both
        if res.returncode == 2:
            assert both.strip().startswith("error:") or "error:" in res.stderr
            if field is not None:
                assert field in res.stderr, f"{kind}: {field!r} not named in: {res.stderr}"
            if text is not None:
                assert text in res.stderr
            assert sorted(p.name for p in folder.iterdir()) == ["m.yaml"]
        else:
            assert field is None and text is None, f"{kind}: planned although {field or text} is wrong"
            assert Schedule.load(out).horizon > 0


# ----------------------------------------------------------------------------- regressions found by the properties
@pytest.mark.parametrize(
    "reference,field",
    [
        (
            {"kind": "viviani", "period_s": 1e300},
            "reference.period_s",
        ),  # was a ValueError traceback from numpy.linspace
        (
            {"kind": "circle", "center": [0, 0, 1], "radius_m": 1.0, "period_s": 1e7},
            "reference.period_s",
        ),  # 2e9 samples: memory
        (
            {"kind": "waypoints", "waypoints": [{"t": 0, "position": [0, 0, 1]}, {"t": 1e-9, "position": [1, 0, 1]}]},
            "reference.waypoints",
        ),
        (
            {"kind": "hover", "position": [0, 0, 1], "duration_s": 0.01},
            "reference.duration_s",
        ),  # shorter than one sample
    ],
)
def test_natural_horizon_too_long_or_too_short_is_named(tmp_path, reference, field):
    from gameflight.config.mission import load_mission

    m = {
        "version": 1,
        "name": "n",
        "reference": reference,
        "game": {"alpha": 0.01},
        "rate_hz": 10.0,
        "vehicle": VEHICLE,
    }
    with pytest.raises(MissionError) as info:
        load_mission(_write(tmp_path, m))
    assert _named(info.value, field), str(info.value)


def test_horizon_shorter_than_one_sample_is_named(tmp_path):
    from gameflight.config.mission import load_mission

    m = {
        "version": 1,
        "name": "n",
        "reference": {"kind": "viviani"},
        "game": {"alpha": 0.01},
        "rate_hz": 10.0,
        "horizon_s": 0.05,
        "vehicle": VEHICLE,
    }
    with pytest.raises(MissionError) as info:
        load_mission(_write(tmp_path, m))
    assert _named(info.value, "horizon_s"), str(info.value)


# ----------------------------------------------------------------------------- atomic schedule under SIGKILL
def test_killed_plan_never_leaves_a_partial_schedule(tmp_path):
    """SIGKILL ``gameflight plan`` at several instants of a long plan: the output is absent or whole."""
    m = {
        "version": 1,
        "name": "long",
        "reference": {"kind": "viviani"},
        "game": {"alpha": 0.01},
        "rate_hz": 1000.0,
        "horizon_s": 60.0,
        "vehicle": VEHICLE,
    }
    mission_path = _write(tmp_path, m)
    env = dict(os.environ, NO_COLOR="1")
    seen = {"absent": 0, "whole": 0}
    for i, delay in enumerate((0.4, 2.5)):
        out = tmp_path / f"s{i}.npz"
        proc = subprocess.Popen(
            gameflight_cmd() + ["plan", str(mission_path), "-o", str(out)],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            time.sleep(delay)
            proc.send_signal(signal.SIGKILL)
        finally:
            proc.wait(timeout=10)
        if out.exists():
            back = Schedule.load(out)  # raises if partial
            assert back.horizon == pytest.approx(60.0) and len(back) == 60001
            seen["whole"] += 1
        else:
            seen["absent"] += 1
    assert seen["absent"] >= 1, seen  # at least one kill landed before the rename


def test_a_file_over_the_size_limit_is_refused_before_parsing(tmp_path):
    from gameflight.config.mission import MAX_FILE_BYTES, load_mission

    path = tmp_path / "big.yaml"
    path.write_bytes(b"version: 1\n" + b"# padding\n" * (MAX_FILE_BYTES // 10 + 1))
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert f"more than the {MAX_FILE_BYTES} allowed" in str(info.value)
