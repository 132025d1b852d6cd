"""Mission files: typed, validated, with every fault named by field path and YAML line.

A mission names its reference (path and yaw), the horizon, the game
parameters alpha and beta, the schedule rate, an optional terminal hold, the
vehicle file, and the ``sitl:`` and ``fly:`` sections. See ``docs/missions.md``.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Annotated, Any, Literal, Optional, Union, get_args

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from gameflight.core.state import G_STANDARD
from gameflight.errors import MissionError, Problem
from gameflight.config.fly import FlyConfig
from gameflight.config.sitl import SitlConfig
from gameflight.config.vehicle import Vehicle

__all__ = ["Mission", "load_mission", "load_vehicle", "load_yaml_file", "MAX_FILE_BYTES", "MAX_SCHEDULE_SAMPLES"]

#: mission and vehicle files larger than this are refused (they are hand-written text)
MAX_FILE_BYTES = 1_000_000
#: YAML documents expanding to more nodes than this are refused (a "billion laughs" bomb)
MAX_YAML_NODES = 100_000
#: horizon x rate may not exceed this many schedule samples (K alone is 320 bytes a sample)
MAX_SCHEDULE_SAMPLES = 2_000_000

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# ---- yaw ------------------------------------------------------------------------------
class ConstantYawSpec(_Strict):
    kind: Literal["constant"] = "constant"
    yaw_deg: Finite = 0.0  #: deg, about world z from world x (ENU: 0 = east, 90 = north)


class VelocityYawSpec(_Strict):
    kind: Literal["velocity"]
    offset_deg: Finite = 0.0  #: deg added to the direction of the horizontal velocity
    min_speed_m_s: Positive = 0.05  #: below this speed the yaw holds


class GivenYawSpec(_Strict):
    kind: Literal["given"]
    times_s: list[NonNegative] = Field(..., min_length=2)
    yaw_deg: list[Finite] = Field(..., min_length=2)

    @model_validator(mode="after")
    def _same_length(self):
        if len(self.times_s) != len(self.yaw_deg):
            raise ValueError(f"times_s has {len(self.times_s)} entries but yaw_deg has {len(self.yaw_deg)}")
        if any(b <= a for a, b in zip(self.times_s, self.times_s[1:])):
            raise ValueError("times_s must be strictly increasing")
        return self


YawSpec = Annotated[Union[ConstantYawSpec, VelocityYawSpec, GivenYawSpec], Field(discriminator="kind")]


# ---- position paths ---------------------------------------------------------------------
class VivianiSpec(_Strict):
    """Table 1: x = a (1 + cos(pi t / 4)), y = a sin(pi t / 4), z = a sin(pi t / 8) + z0."""

    kind: Literal["viviani"]
    a: Positive = 1.0  #: m
    z0: Finite = 1.5  #: m
    period_s: Positive = 16.0  #: s for the whole curve (x, y repeat every period/2)


class CircleSpec(_Strict):
    kind: Literal["circle"]
    center: Vec3  #: m
    radius_m: Positive
    period_s: Positive
    climb_rate_m_s: Finite = 0.0  #: a helix when not zero
    phase_deg: Finite = 0.0
    clockwise: bool = False


class FigureEightSpec(_Strict):
    kind: Literal["figure_eight"]
    center: Vec3
    size_x_m: Positive
    size_y_m: Positive
    period_s: Positive


class HoverSpec(_Strict):
    kind: Literal["hover"]
    position: Vec3
    duration_s: Positive


class LineSpec(_Strict):
    kind: Literal["line"]
    start: Vec3
    end: Vec3
    duration_s: Positive


class Waypoint(_Strict):
    t: NonNegative  #: s
    position: Vec3  #: m


class WaypointsSpec(_Strict):
    """Minimum-snap polynomial through timed waypoints, starting and ending at rest."""

    kind: Literal["waypoints"]
    waypoints: list[Waypoint] = Field(..., min_length=2)

    @field_validator("waypoints")
    @classmethod
    def _increasing(cls, wps):
        for i in range(1, len(wps)):
            if wps[i].t <= wps[i - 1].t:
                raise ValueError(
                    f"waypoint times must be strictly increasing: waypoints[{i}].t = {wps[i].t} s "
                    f"is not after waypoints[{i - 1}].t = {wps[i - 1].t} s"
                )
        return wps


class CsvSpec(_Strict):
    """A sampled reference: a CSV with columns t, x, y, z and yaw (rad) or yaw_deg, fitted with splines."""

    kind: Literal["csv"]
    file: str  #: path relative to the mission file


PathSpec = Annotated[
    Union[VivianiSpec, CircleSpec, FigureEightSpec, HoverSpec, LineSpec, WaypointsSpec, CsvSpec],
    Field(discriminator="kind"),
]


class GameSpec(_Strict):
    """The two tuning knobs of the game (eq. 18)."""

    alpha: Positive  #: control penalty: lower tracks tighter with more effort
    beta: Annotated[float, Field(gt=0.0)] = math.inf  #: disturbance penalty: lower is more robust; inf = LQR

    @field_validator("beta")
    @classmethod
    def _beta_not_nan(cls, v):
        if math.isnan(v):
            raise ValueError("beta must be a positive number or inf, not NaN")
        return v


class Mission(_Strict):
    """A whole mission (see docs/missions.md)."""

    version: Literal[1]
    name: str = Field(..., min_length=1, max_length=200)
    description: str = ""
    reference: PathSpec
    yaw: YawSpec = ConstantYawSpec()
    #: how long the reference is flown (s); default: the path's natural duration (one period of a curve)
    horizon_s: Optional[Positive] = None
    #: hover at the final point after the reference (s), so the gains do not fall to zero at t_f
    terminal_hold_s: NonNegative = 0.0
    game: GameSpec
    rate_hz: Annotated[float, Field(ge=10.0, le=1000.0, allow_inf_nan=False)] = 200.0  #: schedule and controller rate
    gravity_m_s2: Annotated[float, Field(gt=0.0, le=30.0, allow_inf_nan=False)] = G_STANDARD
    vehicle: str  #: vehicle file, relative to the mission file (or a name under configs/vehicles/)
    sitl: SitlConfig = SitlConfig()
    fly: FlyConfig = FlyConfig()

    # Filled in by load_mission (not part of the file):
    vehicle_config: Optional[Vehicle] = Field(None, exclude=True)
    source_path: Optional[str] = Field(None, exclude=True)
    source_sha256: Optional[str] = Field(None, exclude=True)

    @property
    def g(self) -> float:
        return self.gravity_m_s2

    @property
    def base_dir(self) -> Path:
        return Path(self.source_path).parent if self.source_path else Path.cwd()

    def build_reference(self):
        """The :class:`gameflight.core.references.Reference` this mission flies (with its terminal hold)."""
        from gameflight.config.reference_builder import build_reference

        return build_reference(self)

    def with_game(self, alpha: float | None = None, beta: float | None = None) -> "Mission":
        """This mission with the game's alpha and/or beta (eq. 18) replaced, validated like the file.

        ``None`` keeps the mission's value; with both ``None`` the mission itself is returned.
        Raises :class:`~gameflight.errors.MissionError` with one :class:`~gameflight.errors.Problem`
        at ``game.alpha`` or ``game.beta`` whose message ends ``(alpha = A, beta = B)``.
        """
        if alpha is None and beta is None:
            return self
        a = self.game.alpha if alpha is None else alpha
        b = self.game.beta if beta is None else beta
        try:
            game = GameSpec(alpha=a, beta=b)
        except ValidationError as exc:
            err = exc.errors(include_url=False)[0]
            field = ".".join(["game", *(str(p) for p in err["loc"])])
            problem = Problem(path=field, message=f"{err['msg']} (alpha = {a}, beta = {b})", file=self.source_path)
            raise MissionError([problem], file=self.source_path) from None
        return self.model_copy(update={"game": game})


# ---- loading ---------------------------------------------------------------------------
class _LineLoader(yaml.SafeLoader):
    """SafeLoader that keeps nodes so problems can be reported with a line number."""


def _yaml_nodes_size(node, memo: dict) -> int:
    key = id(node)
    if key in memo:
        return memo[key]
    memo[key] = 1  # guards against recursive aliases
    if isinstance(node, yaml.MappingNode):
        size = 1 + sum(_yaml_nodes_size(k, memo) + _yaml_nodes_size(v, memo) for k, v in node.value)
    elif isinstance(node, yaml.SequenceNode):
        size = 1 + sum(_yaml_nodes_size(v, memo) for v in node.value)
    else:
        size = 1
    memo[key] = size
    return size


def _line_map(node, path=(), out=None) -> dict:
    """Map each field path (tuple of keys / indices) to the 1-based line where it starts."""
    if out is None:
        out = {}
    out[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            key = k.value if isinstance(k, yaml.ScalarNode) else str(k.start_mark.line)
            out[path + (key,)] = k.start_mark.line + 1
            _line_map(v, path + (key,), out)
            out[path + (key,)] = k.start_mark.line + 1
    elif isinstance(node, yaml.SequenceNode):
        for i, v in enumerate(node.value):
            _line_map(v, path + (i,), out)
    return out


def load_yaml_file(path: Path, what: str = "mission") -> tuple[Any, dict, bytes]:
    """Read a YAML file safely: (data, line map, raw bytes). Raises MissionError with a clear message."""
    fname = str(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise MissionError([Problem(path="", message=f"{what} file not found", file=fname)], file=fname) from None
    except IsADirectoryError:
        raise MissionError([Problem(path="", message=f"{what} file is a directory", file=fname)], file=fname) from None
    except OSError as exc:
        raise MissionError([Problem(path="", message=f"cannot read the {what} file: {exc.strerror}", file=fname)], file=fname) from None
    if len(raw) > MAX_FILE_BYTES:
        raise MissionError(f"{what} file is {len(raw)} bytes, more than the {MAX_FILE_BYTES} allowed", file=fname)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise MissionError(
            [Problem(path="", message=f"not UTF-8 text (invalid byte 0x{raw[exc.start]:02x} at byte {exc.start})", line=line, file=fname)],
            file=fname,
        ) from None
    if "\x00" in text:
        raise MissionError(f"{what} file holds a NUL character: not a text file", file=fname)
    try:
        loader = _LineLoader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                raise MissionError(f"{what} file is empty", file=fname)
            size = _yaml_nodes_size(node, {})
            if size > MAX_YAML_NODES:
                raise MissionError(
                    f"{what} file expands to {size} YAML nodes (more than {MAX_YAML_NODES}): aliases too deep (a YAML bomb?)",
                    file=fname,
                )
            lines = _line_map(node)
            data = loader.construct_document(node)
        finally:
            loader.dispose()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        msg = f"YAML syntax error: {exc.problem or exc.context}"
        raise MissionError([Problem(path="", message=msg, line=line, file=fname)], file=fname) from None
    except yaml.YAMLError as exc:
        raise MissionError(f"YAML error: {exc}", file=fname) from None
    except RecursionError:
        raise MissionError(f"{what} file is nested too deeply", file=fname) from None
    if not isinstance(data, dict):
        raise MissionError(
            [Problem(path="", message=f"the top level must be a mapping of keys, got {type(data).__name__}", line=1, file=fname)],
            file=fname,
        )
    return data, lines, raw


def _problems_from(exc: ValidationError, lines: dict, fname: str, prefix: tuple = ()) -> list[Problem]:
    problems = []
    for err in exc.errors(include_url=False):
        raw_loc = err["loc"]
        # pydantic puts the tag of a discriminated union into the location (reference.viviani.a):
        # drop it where it follows a union field, keep real fields of the same name
        loc = tuple(
            x for i, x in enumerate(raw_loc) if not (i > 0 and raw_loc[i - 1] in _UNION_FIELDS and x in _UNION_TAGS)
        )
        if err["type"] in ("union_tag_invalid", "union_tag_not_found"):
            loc = loc + ("kind",)
        # the line of the deepest path that exists in the file
        line = None
        for k in range(len(loc), -1, -1):
            if prefix + loc[:k] in lines:
                line = lines[prefix + loc[:k]]
                break
        path = ""
        for part in loc:
            path += f"[{part}]" if isinstance(part, int) else (f".{part}" if path else str(part))
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key (not part of the format; check its spelling)"
        elif err["type"] == "missing":
            msg = "required key is missing"
        elif err["type"] == "union_tag_invalid":
            ctx = err.get("ctx", {})
            msg = f"unknown kind {ctx.get('tag')!r}; expected one of {ctx.get('expected_tags')}"
        elif err["type"] == "union_tag_not_found":
            msg = "required key is missing (it says which kind of " + str(loc[0] if loc else "value") + " this is)"
        if "input" in err and err["type"] not in ("missing", "extra_forbidden") and not isinstance(err["input"], (dict, list)):
            shown = repr(err["input"])
            if len(shown) > 60:
                shown = shown[:57] + "..."
            msg += f" (got {shown})"
        problems.append(Problem(path=path, message=msg, line=line, file=fname))
    return problems


_UNION_FIELDS = {"reference", "yaw"}
#: every `kind` of the discriminated unions, read off the spec models (so a new kind is never missed)
_UNION_TAGS = {
    tag
    for union in (PathSpec, YawSpec)
    for model in get_args(get_args(union)[0])
    for tag in get_args(model.model_fields["kind"].annotation)
}


def _resolve_vehicle(name: str, base: Path) -> Path:
    cand = [base / name, Path(name)]
    if not name.endswith((".yaml", ".yml")):
        for d in [base, *base.parents, Path.cwd()]:
            cand.append(d / "configs" / "vehicles" / f"{name}.yaml")
    for c in cand:
        if c.is_file():
            return c
    raise FileNotFoundError(name)


def _natural_duration(spec) -> tuple[float, tuple] | None:
    """(seconds, field path) of a path's own duration (one period of a curve), None for a CSV (not read yet)."""
    if spec.kind in ("viviani", "circle", "figure_eight"):
        return float(spec.period_s), ("reference", "period_s")
    if spec.kind in ("hover", "line"):
        return float(spec.duration_s), ("reference", "duration_s")
    if spec.kind == "waypoints":
        return float(spec.waypoints[-1].t), ("reference", "waypoints")
    return None


def load_vehicle(path: str | Path) -> Vehicle:
    """Load and validate a vehicle file (configs/vehicles/*.yaml)."""
    path = Path(path)
    data, lines, _ = load_yaml_file(path, what="vehicle")
    try:
        return Vehicle.model_validate(data)
    except ValidationError as exc:
        raise MissionError(_problems_from(exc, lines, str(path)), file=str(path)) from None


def load_mission(path: str | Path) -> Mission:
    """Load, validate and resolve a mission file.

    Raises
    ------
    MissionError
        With one :class:`~gameflight.errors.Problem` per fault (field path, YAML line).
    """
    path = Path(path)
    fname = str(path)
    data, lines, raw = load_yaml_file(path, what="mission")
    try:
        mission = Mission.model_validate(data)
    except ValidationError as exc:
        raise MissionError(_problems_from(exc, lines, fname), file=fname) from None
    base = path.resolve().parent
    try:
        vpath = _resolve_vehicle(mission.vehicle, base)
    except FileNotFoundError:
        raise MissionError(
            [Problem(path="vehicle", message=f"vehicle file not found: {mission.vehicle!r} (looked beside the mission and in configs/vehicles/)", line=lines.get(("vehicle",)), file=fname)],
            file=fname,
        ) from None
    vehicle = load_vehicle(vpath)
    digest = hashlib.sha256(raw + b"\0" + vpath.read_bytes()).hexdigest()
    rate = mission.rate_hz
    problems = []
    # the horizon flown: horizon_s, else the path's natural duration (a CSV's is known only once it is read)
    span = (mission.horizon_s, ("horizon_s",)) if mission.horizon_s is not None else _natural_duration(mission.reference)
    if span is not None:
        horizon, where = span
        samples = (horizon + mission.terminal_hold_s) * rate
        field_path = ".".join(where)
        if samples > MAX_SCHEDULE_SAMPLES:
            problems.append(
                Problem(path=field_path, message=f"a horizon of {horizon:g} s at rate_hz {rate:g} is {samples:.3g} schedule samples, more than {MAX_SCHEDULE_SAMPLES}", line=lines.get(where), file=fname)
            )
        elif horizon * rate < 1.0:
            problems.append(
                Problem(path=field_path, message=f"a horizon of {horizon:g} s is shorter than one schedule period at rate_hz {rate:g} (1/rate = {1.0 / rate:g} s)", line=lines.get(where), file=fname)
            )
    if problems:
        raise MissionError(problems, file=fname)
    return mission.model_copy(update={"vehicle_config": vehicle, "source_path": str(path.resolve()), "source_sha256": digest})
