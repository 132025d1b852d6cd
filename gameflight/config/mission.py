"""Mission files: typed, validated, with every fault named by field path and YAML line.

A mission names its reference (path and yaw), the horizon, the game
parameters alpha and beta, the schedule rate, an optional terminal hold, the
vehicle file, and the ``sitl:`` and ``fly:`` sections. See ``docs/missions.md``.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

import yaml
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, field_validator

from gameflight.config.files import BoundedReadError, read_bounded
from gameflight.config.fly import FlyConfig, MavlinkPoseSpec, MocapPoseSpec, UdpPoseSpec
from gameflight.config.references import (
    PATH_SPECS,
    YAW_SPECS,
    ConstantYawSpec,
    PathSpec,
    YawSpec,
    build_reference,
    kind_of,
)
from gameflight.config.shipped import find_mission, shipped_vehicle, shipped_vehicles
from gameflight.config.sitl import SitlConfig
from gameflight.config.vehicle import Vehicle
from gameflight.core.augment import DEFAULT_INTEGRAL_ENGAGE, DEFAULT_INTEGRAL_LIMIT, DEFAULT_INTEGRAL_WEIGHT
from gameflight.core.references.base import Reference
from gameflight.core.schedule import MAX_SAMPLES
from gameflight.core.state import G_STANDARD
from gameflight.errors import InputError, MissionError, Problem

__all__ = [
    "Mission",
    "GameSpec",
    "IntegralSpec",
    "load_mission",
    "load_vehicle",
    "load_yaml_file",
    "MAX_FILE_BYTES",
    "MAX_SCHEDULE_SAMPLES",
]

#: mission and vehicle files larger than this are refused (they are hand-written text)
MAX_FILE_BYTES = 1_000_000
#: YAML documents expanding to more nodes than this are refused (a "billion laughs" bomb)
MAX_YAML_NODES = 100_000
#: horizon x rate may not exceed this many schedule samples (K alone is 320 bytes a sample): the format's own limit
MAX_SCHEDULE_SAMPLES = MAX_SAMPLES

Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class IntegralSpec(_Strict):
    """``game.integral``: the integral of the position error as 3 more game states (beyond the paper).

    ``xi_dot = p - p*`` (m s, world frame), weighted ``w_xi`` in the game's cost
    (``Q_w = diag(I_10, w_xi I_3)``); the controller clamps each ``|xi_i|`` to
    ``limit_m_s``, freezes it while a command is clipped and while ``||p - p*||`` exceeds
    ``engage_m`` (anti-windup: integral separation; null integrates always).
    """

    weight: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = (
        DEFAULT_INTEGRAL_WEIGHT  #: w_xi (default 1: the paper's unit weight on every error state), 1/(m s)^2
    )
    limit_m_s: Positive = DEFAULT_INTEGRAL_LIMIT  #: clamp of each |xi_i|, m s
    #: integrate only while the position error is below this, m (default 0.5); null: always
    engage_m: Optional[Positive] = DEFAULT_INTEGRAL_ENGAGE


def _integral_shorthand(v):
    """``integral: true`` means the defaults, ``false`` none."""
    if v is True:
        return {}
    if v is False:
        return None
    return v


class GameSpec(_Strict):
    """The tuning knobs of the game (eq. 18) and its optional extensions (docs/missions.md, "game")."""

    alpha: Positive  #: control penalty: lower tracks tighter with more effort
    beta: Annotated[float, Field(gt=0.0)] = math.inf  #: disturbance penalty: lower is more robust; inf = LQR
    #: integral action (3 states); null (the default): none, the paper's game
    integral: Annotated[Optional[IntegralSpec], BeforeValidator(_integral_shorthand)] = None
    #: model the autopilot's rate loop (the vehicle file's ``rate_loop``) as a first-order lag (3 states)
    rate_lag: bool = False

    @field_validator("beta")
    @classmethod
    def _beta_not_nan(cls, v):
        if math.isnan(v):
            raise ValueError("beta must be a positive number or inf, not NaN")
        return v

    @property
    def extended(self) -> bool:
        """Whether any extension beyond the paper's 10-state game is on."""
        return self.integral is not None or self.rate_lag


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
    #: vehicle file, relative to the mission file, or a name: configs/vehicles/NAME.yaml beside the mission (or
    #: above it, or in the working folder), else the shipped vehicle NAME (``gameflight missions`` lists them)
    vehicle: str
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

    def build_reference(self) -> Reference:
        """The :class:`~gameflight.core.references.base.Reference` this mission flies (horizon, terminal hold).

        Raises
        ------
        MissionError
            A fault found while building (a CSV that cannot be read, a path its class refuses),
            reported at ``reference``.
        """
        fname = self.source_path
        try:
            return build_reference(
                self.reference,
                self.yaw if "yaw" in self.model_fields_set else None,
                self.base_dir,
                horizon_s=self.horizon_s,
                terminal_hold_s=self.terminal_hold_s,
            )
        except MissionError:
            raise
        except InputError as exc:
            raise MissionError([Problem(path="reference", message=str(exc), file=fname)], file=fname) from None
        except (ValueError, ArithmeticError) as exc:  # numpy or scipy refusing extreme values (1e-300 s, 1e308 s)
            field_path = "reference"
            if "yaw" in self.model_fields_set:
                try:
                    self.yaw.build()
                except (ValueError, ArithmeticError):
                    field_path = "yaw"
            message = f"cannot be built from these values: {_first_line(exc)}"
            raise MissionError([Problem(path=field_path, message=message, file=fname)], file=fname) from None

    def with_game(self, alpha: float | None = None, beta: float | None = None) -> Mission:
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
            game = GameSpec.model_validate({**self.game.model_dump(), "alpha": a, "beta": b})
        except ValidationError as exc:
            err = exc.errors(include_url=False)[0]
            field = ".".join(["game", *(str(p) for p in err["loc"])])
            problem = Problem(path=field, message=f"{err['msg']} (alpha = {a}, beta = {b})", file=self.source_path)
            raise MissionError([problem], file=self.source_path) from None
        return self.model_copy(update={"game": game})

    def with_sitl_start(
        self, position: tuple[float, float, float] | None = None, rate_time_constant_s: float | None = None
    ) -> Mission:
        """This mission with the simulated vehicle's start and rate lag replaced (``sitl --initial-position``,
        ``--rate-lag``), validated like the file.

        ``position`` (m, world z up) starts the plant there at rest and level (yaw 0); ``z <= 0`` is on the
        ground. ``rate_time_constant_s`` is the plant's first-order body-rate lag (s). ``None`` keeps the
        mission's value. Raises :class:`~gameflight.errors.InputError` naming the option.
        """
        sitl = self.sitl
        if position is not None:
            try:
                start = type(sitl.initial_state)(position=tuple(float(x) for x in position))
            except (ValidationError, TypeError, ValueError) as exc:
                raise InputError(f"--initial-position {position!r}: {_first_line(exc)}") from None
            if not all(math.isfinite(x) for x in start.position):
                raise InputError(f"--initial-position {list(position)}: must be three finite numbers (m)")
            sitl = sitl.model_copy(update={"initial_state": start})
        if rate_time_constant_s is not None:
            try:
                plant = type(sitl.plant).model_validate(
                    {**sitl.plant.model_dump(), "rate_time_constant_s": float(rate_time_constant_s)}
                )
            except ValidationError as exc:
                msg = exc.errors(include_url=False)[0]["msg"]
                raise InputError(f"--rate-lag {rate_time_constant_s!r}: {msg}") from None
            sitl = sitl.model_copy(update={"plant": plant})
        return self if sitl is self.sitl else self.model_copy(update={"sitl": sitl})

    def with_extensions(self, integral: bool | None = None, rate_lag: bool | None = None) -> Mission:
        """This mission with the game's extensions switched on or off (``None`` keeps the mission's choice).

        ``integral=True`` keeps the mission's ``game.integral`` section if it has one, else the defaults
        (:class:`IntegralSpec`); ``False`` removes it. ``rate_lag`` sets ``game.rate_lag``.
        ``with_extensions(False, False)`` is the paper's 10-state game.
        """
        update = {}
        if integral is not None:
            update["integral"] = (self.game.integral or IntegralSpec()) if integral else None
        if rate_lag is not None:
            update["rate_lag"] = bool(rate_lag)
        if not update:
            return self
        return self.model_copy(update={"game": self.game.model_copy(update=update)})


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


def _duplicate_keys(root, what: str, fname: str) -> list[Problem]:
    """One :class:`Problem` per key given twice in one mapping (PyYAML would keep the last silently).

    Named by field path, with both lines: ``game.alpha: key 'alpha' given twice (lines 17 and 19)``.
    """
    problems: list[Problem] = []
    stack: list = [((), root)]
    seen: set = set()
    while stack:
        path, node = stack.pop()
        if id(node) in seen:  # an alias: checked where it was defined
            continue
        seen.add(id(node))
        if isinstance(node, yaml.MappingNode):
            first: dict = {}
            for k, v in node.value:
                if isinstance(k, yaml.ScalarNode) and k.tag != "tag:yaml.org,2002:merge":
                    key = k.value
                    line = k.start_mark.line + 1
                    if key in first:
                        dotted = ".".join(str(p) if not isinstance(p, int) else f"[{p}]" for p in (*path, key))
                        problems.append(
                            Problem(
                                path=dotted.replace(".[", "["),
                                message=(
                                    f"key {key!r} given twice in the {what} file (lines {first[key]} and {line}): "
                                    "keep one"
                                ),
                                line=line,
                                file=fname,
                            )
                        )
                    else:
                        first[key] = line
                    stack.append(((*path, key), v))
                else:
                    stack.append((path, v))
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                stack.append(((*path, i), v))
    return sorted(problems, key=lambda p: p.line or 0)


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
    try:  # the size is checked before reading; a FIFO, a device or a directory is refused (config/files.py)
        raw = read_bounded(path, MAX_FILE_BYTES, f"{what} file")
    except BoundedReadError as exc:
        raise MissionError([Problem(path="", message=exc.message, file=fname)], file=fname) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise MissionError(
            [
                Problem(
                    path="",
                    message=f"not UTF-8 text (invalid byte 0x{raw[exc.start]:02x} at byte {exc.start})",
                    line=line,
                    file=fname,
                )
            ],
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
                    f"{what} file expands to {size} YAML nodes (more than {MAX_YAML_NODES}): "
                    "aliases too deep (a YAML bomb?)",
                    file=fname,
                )
            duplicates = _duplicate_keys(node, what, fname)
            if duplicates:
                raise MissionError(duplicates, file=fname)
            lines = _line_map(node)
            try:
                data = loader.construct_document(node)
            except (ValueError, TypeError, OverflowError, ArithmeticError) as exc:
                # a scalar its constructor refuses: a 5000-digit int (Python's int-string limit), 2024-13-45
                raise _scalar_problem(node, exc, what, fname) from None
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
            [
                Problem(
                    path="",
                    message=f"the top level must be a mapping of keys, got {type(data).__name__}",
                    line=1,
                    file=fname,
                )
            ],
            file=fname,
        )
    return data, lines, raw


def _scalar_problem(root, exc: Exception, what: str, fname: str) -> MissionError:
    """The MissionError naming the field of the first scalar of ``root`` that cannot be constructed (else ``exc``)."""
    probe = _LineLoader("")
    stack: list = [((), root)]
    seen: set = set()
    while stack:
        path, node = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, yaml.ScalarNode):
            try:
                probe.construct_object(node, deep=True)
            except Exception as err:  # the constructor's own error class: ValueError, OverflowError, ...
                shown = node.value if len(node.value) <= 40 else node.value[:20] + "..." + node.value[-8:]
                dotted = ".".join(str(p) if not isinstance(p, int) else f"[{p}]" for p in path).replace(".[", "[")
                msg = f"{_first_line(err)} (got {shown!r}, {len(node.value)} characters)"
                line = node.start_mark.line + 1
                return MissionError([Problem(path=dotted, message=msg, line=line, file=fname)], file=fname)
        elif isinstance(node, yaml.MappingNode):
            for k, v in reversed(node.value):
                key = k.value if isinstance(k, yaml.ScalarNode) else str(k.start_mark.line)
                stack.append((path + (key,), v))
                stack.append((path, k))
        elif isinstance(node, yaml.SequenceNode):
            for i, v in reversed(list(enumerate(node.value))):
                stack.append((path + (i,), v))
    return MissionError(f"{what} file: a value cannot be read: {_first_line(exc)}", file=fname)


def _first_line(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _problems_from(
    exc: ValidationError,
    lines: dict,
    fname: str,
    prefix: tuple = (),
    *,
    union_fields: frozenset | set | None = None,
    union_tags: frozenset | set | None = None,
) -> list[Problem]:
    """One :class:`Problem` per pydantic error, with its dotted path and YAML line.

    ``union_fields`` / ``union_tags``: the fields holding a discriminated union and the union's tags
    (default: the mission's); pydantic's tag in the location after such a field is dropped.
    """
    union_fields = _UNION_FIELDS if union_fields is None else union_fields
    union_tags = _UNION_TAGS if union_tags is None else union_tags
    problems = []
    for err in exc.errors(include_url=False):
        raw_loc = err["loc"]
        # pydantic puts the tag of a discriminated union into the location (reference.viviani.a):
        # drop it where it follows a union field, keep real fields of the same name
        loc = tuple(
            x for i, x in enumerate(raw_loc) if not (i > 0 and raw_loc[i - 1] in union_fields and x in union_tags)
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
        if (
            "input" in err
            and err["type"] not in ("missing", "extra_forbidden")
            and not isinstance(err["input"], (dict, list))
        ):
            shown = repr(err["input"])
            if len(shown) > 60:
                shown = shown[:57] + "..."
            msg += f" (got {shown})"
        problems.append(Problem(path=path, message=msg, line=line, file=fname))
    return problems


_UNION_FIELDS = {"reference", "yaw", "pose"}
#: every `kind` of the discriminated unions, read off the spec classes (so a new kind is never missed)
_UNION_TAGS = {kind_of(spec) for spec in PATH_SPECS + YAW_SPECS + (MavlinkPoseSpec, UdpPoseSpec, MocapPoseSpec)}


def _resolve_vehicle(name: str, base: Path) -> Path:
    """A vehicle file: ``NAME.yaml``/``.yml`` beside the mission or as given; a bare name is
    ``configs/vehicles/NAME.yaml`` beside the mission, in a folder above it or in the working folder,
    else the shipped vehicle of that name (:mod:`gameflight.config.shipped`).

    Only a YAML name is ever opened: ``vehicle: /etc/passwd`` is "not found", its content is never read
    (nor echoed in an error).
    """
    if name.endswith((".yaml", ".yml")):
        cand = [base / name, Path(name)]
    else:
        cand = [d / "configs" / "vehicles" / f"{name}.yaml" for d in [base, *base.parents, Path.cwd()]]
        shipped = shipped_vehicle(name)
        if shipped is not None:
            cand.append(shipped)
    for c in cand:
        if c.is_file():
            return c
    raise FileNotFoundError(name)


def _shipped_hint(name: str) -> str:
    """``; to use the shipped one, say vehicle: quad_690g`` when a missing path names a shipped vehicle's file
    (a shipped mission copied out of its folder keeps ``../configs/vehicles/quad_690g.yaml``)."""
    stem = Path(name).stem
    if stem != name and shipped_vehicle(stem) is not None:
        return f"; to use the shipped one, say vehicle: {stem}"
    return ""


def load_vehicle(path: str | Path) -> Vehicle:
    """Load and validate a vehicle file (configs/vehicles/*.yaml)."""
    return _load_vehicle(Path(path))[0]


def _load_vehicle(path: Path) -> tuple[Vehicle, bytes]:
    """The vehicle and the bytes it was read from (read once, bounded)."""
    data, lines, raw = load_yaml_file(path, what="vehicle")
    try:
        return Vehicle.model_validate(data), raw
    except ValidationError as exc:
        raise MissionError(_problems_from(exc, lines, str(path)), file=str(path)) from None


def load_mission(path: str | Path) -> Mission:
    """Load, validate and resolve a mission file: a path, or the bare name of a shipped mission (``viviani``).

    Raises
    ------
    MissionError
        With one :class:`~gameflight.errors.Problem` per fault (field path, YAML line).
    """
    path, _ = find_mission(path)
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
            [
                Problem(
                    path="vehicle",
                    message=(
                        f"vehicle file not found: {mission.vehicle!r} (a .yaml file beside the mission, "
                        "or a name under configs/vehicles/ or of a shipped vehicle: "
                        f"{', '.join(v.name for v in shipped_vehicles()) or 'none installed'})"
                        + _shipped_hint(mission.vehicle)
                    ),
                    line=lines.get(("vehicle",)),
                    file=fname,
                )
            ],
            file=fname,
        ) from None
    vehicle, vraw = _load_vehicle(vpath)
    digest = hashlib.sha256(raw + b"\0" + vraw).hexdigest()
    rate = mission.rate_hz
    problems = []
    # the horizon flown: horizon_s, else the path's natural duration (a CSV's is known only once it is read)
    span = (
        (mission.horizon_s, ("horizon_s",)) if mission.horizon_s is not None else mission.reference.natural_duration()
    )
    if span is not None:
        horizon, where = span
        samples = (horizon + mission.terminal_hold_s) * rate
        field_path = ".".join(where)
        if samples > MAX_SCHEDULE_SAMPLES:
            problems.append(
                Problem(
                    path=field_path,
                    message=(
                        f"a horizon of {horizon:g} s at rate_hz {rate:g} is {samples:.3g} schedule samples, "
                        f"more than {MAX_SCHEDULE_SAMPLES}"
                    ),
                    line=lines.get(where),
                    file=fname,
                )
            )
        elif horizon * rate < 1.0:
            problems.append(
                Problem(
                    path=field_path,
                    message=(
                        f"a horizon of {horizon:g} s is shorter than one schedule period at rate_hz {rate:g} "
                        f"(1/rate = {1.0 / rate:g} s)"
                    ),
                    line=lines.get(where),
                    file=fname,
                )
            )
    if problems:
        raise MissionError(problems, file=fname)
    return mission.model_copy(
        update={"vehicle_config": vehicle, "source_path": str(path.resolve()), "source_sha256": digest}
    )
