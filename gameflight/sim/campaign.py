"""Monte Carlo campaigns: batches of uncertain flights, their result rows, the results file and the statistics.

One task flies one batch: flights (worlds) ``i`` of one mission with one controller
(:func:`fly_task`, a top-level function so that a worker process or a Dask worker can run it). Each
world's ``sitl`` section comes from :func:`gameflight.config.campaign.flight_sitl` (the master seed and
the index only) and the batch is flown by :func:`gameflight.sim.batch.simulate_batch`, so a row depends
on neither the batch it was flown in nor the worker.

A row (:func:`columns`): the flight index, mission, controller, ``sitl`` seed, the drawn quantities, and the
scores of :class:`~gameflight.sim.metrics.FlightSummary` with the outcome of
:func:`~gameflight.sim.metrics.flight_outcome`. The results file is a CSV (:class:`ResultsFile`): appended
and flushed a batch at a time, read back on ``--resume``, sorted at the end of a run.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from gameflight.config.campaign import CONTROLLER_VARIANTS, Campaign, flight_sitl, variant_mission
from gameflight.config.mission import Mission
from gameflight.core.schedule import Schedule
from gameflight.errors import InputError
from gameflight.planner import plan
from gameflight.sim.batch import simulate_batch
from gameflight.sim.metrics import OUTCOMES, flight_outcome, wilson_interval

__all__ = [
    "CampaignTask",
    "fly_task",
    "columns",
    "flight_row",
    "schedule_for",
    "ResultsFile",
    "format_cell",
    "parse_row",
    "ControllerStats",
    "summarize",
    "METRIC_COLUMNS",
    "ID_COLUMNS",
    "error_cdfs",
    "error_by_parameter",
    "outcome_counts",
]

#: the columns naming a flight
ID_COLUMNS = ("flight", "mission", "controller", "seed")
#: the scores of a flight (m, deg, s); empty for a flight not flown to its end
METRIC_COLUMNS = (
    "outcome",
    "outcome_t_s",
    "max_error_m",
    "rms_error_m",
    "max_yaw_error_deg",
    "saturation_time_s",
    "convergence_time_s",
    "final_error_m",
)
_TEXT_COLUMNS = {"mission", "controller", "outcome"}
_INT_COLUMNS = {"flight", "seed"}


def columns(campaign: Campaign) -> tuple[str, ...]:
    """The result columns of ``campaign``: ids, the drawn quantities (in :data:`QUANTITIES` order), scores."""
    return ID_COLUMNS + tuple(q.key for q in campaign.uncertain.drawn()) + METRIC_COLUMNS


@dataclass(frozen=True)
class CampaignTask:
    """One batch: flights ``flights`` of mission ``mission_index`` flown by ``controller``."""

    campaign: Campaign
    mission_index: int
    controller: str
    flights: tuple[int, ...]


_SCHEDULES: dict[tuple, Schedule] = {}


def schedule_for(mission: Mission, controller: str) -> Schedule:
    """The schedule the controller flies on ``mission`` (planned once per process and variant).

    Raises the planner's :class:`~gameflight.errors.InputError` (no saddle point, unstable at rate).
    """
    planned = variant_mission(mission, controller)
    key = (mission.source_sha256, planned.game.model_dump_json())
    if key not in _SCHEDULES:
        _SCHEDULES[key] = plan(planned)
    return _SCHEDULES[key]


def flight_row(
    campaign: Campaign, mission: Mission, controller: str, index: int, world: dict[str, float], seed: int, result
) -> dict[str, Any]:
    """The row of one flight; ``result`` the FlightResult, or None for a flight not flown to its end."""
    row: dict[str, Any] = {"flight": index, "mission": mission.name, "controller": controller, "seed": seed}
    row.update(world)
    if result is None:
        row.update({c: None for c in METRIC_COLUMNS})
        row["outcome"] = "diverged"
        return row
    s = result.summary()
    variant = CONTROLLER_VARIANTS[controller]
    outcome, when = flight_outcome(
        result,
        s,
        tracked_max_error_m=campaign.outcome.tracked_max_error_m,
        diverged_error_m=campaign.outcome.diverged_error_m,
        max_position_error_m=mission.fly.max_position_error_m,
        hover_pinned_s=mission.fly.hover_estimator.pinned_s if variant.hover_estimator else math.inf,
    )
    row.update(
        {
            "outcome": outcome,
            "outcome_t_s": when,
            "max_error_m": s.max_error_m,
            "rms_error_m": s.rms_error_m,
            "max_yaw_error_deg": s.max_yaw_error_deg,
            "saturation_time_s": s.saturation_time_s,
            "convergence_time_s": s.convergence_time_s,
            "final_error_m": s.final_error_m,
        }
    )
    return row


def fly_task(task: CampaignTask) -> list[dict[str, Any]]:
    """Fly one batch; one row per flight, in the order of ``task.flights``.

    A flight that cannot be flown to its end (a non-finite command: :class:`~gameflight.errors.FlightAborted`
    in a single flight) stops alone in the engine's batch (``aborted="keep"``) and its row is ``diverged``.
    """
    campaign = task.campaign
    mission = campaign.mission_configs[task.mission_index]
    variant = CONTROLLER_VARIANTS[task.controller]
    planned = variant_mission(mission, task.controller)
    schedule = schedule_for(mission, task.controller)
    drawn = [flight_sitl(campaign, mission, i) for i in task.flights]
    sitls = [s for _, s in drawn]
    flown = simulate_batch(
        planned,
        schedule,
        sitls,
        variant.base,
        hover_estimator=variant.hover_estimator,
        keep_series=True,
        aborted="keep",
    )
    results = [None if "aborted" in r.meta else r for r in flown]
    return [
        flight_row(campaign, mission, task.controller, i, world, sitl.seed, r)
        for i, (world, sitl), r in zip(task.flights, drawn, results)
    ]


# ---- the results file ------------------------------------------------------------------------------
def format_cell(value: Any) -> str:
    """A CSV cell: floats as ``repr`` (read back exactly), None as empty."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def parse_row(cells: dict[str, str]) -> dict[str, Any]:
    """A row read back: ints, floats and text as written (empty: None)."""
    row: dict[str, Any] = {}
    for k, v in cells.items():
        if k is None or v is None:  # csv.DictReader: more cells than the header (k None), or fewer (v None)
            raise ValueError("the row does not have the header's number of cells")
        if k in _TEXT_COLUMNS:
            row[k] = v
        elif v == "":
            row[k] = None
        else:
            try:
                row[k] = int(v) if k in _INT_COLUMNS else float(v)
            except ValueError:
                raise ValueError(f"column {k}: {v!r} is not a number") from None
    return row


class ResultsFile:
    """The CSV of a campaign's rows (header: :func:`columns`), appended a batch at a time.

    Each :meth:`append` writes whole lines, flushes and syncs them: a run stopped at any moment (Ctrl-C, kill)
    leaves every finished batch on disk. :meth:`done_keys` reads a file back for ``--resume`` (a last line
    cut by a kill is dropped); :meth:`finish` rewrites it sorted by mission, controller and flight, so that a
    run resumed any number of times ends with the same bytes as one that never stopped.
    """

    def __init__(self, path: Path, columns: Sequence[str]):
        self.path = Path(path)
        self.columns = tuple(columns)
        self._fh = None

    def header_of_existing(self) -> Optional[tuple[str, ...]]:
        """The header of the file on disk (None: no file, or empty)."""
        if not self.path.exists() or self.path.stat().st_size == 0:
            return None
        with open(self.path, encoding="utf-8", newline="") as fh:
            first = fh.readline()
        return tuple(next(csv.reader([first]))) if first.endswith("\n") else None

    def _drop_cut_line(self) -> None:
        """Truncate the file after its last complete line (a kill can cut the last one)."""
        with open(self.path, "rb+") as fh:
            data = fh.read()
            end = data.rfind(b"\n") + 1
            if end < len(data):
                fh.truncate(end)

    def read_rows(self) -> list[dict[str, Any]]:
        """Every complete row of the file."""
        if self.header_of_existing() is None:
            return []
        with open(self.path, encoding="utf-8", newline="") as fh:
            text = fh.read()
        text = text[: text.rfind("\n") + 1]
        rows, seen = [], {}
        reader = csv.DictReader(text.splitlines())
        for cells in reader:
            line = reader.line_num
            try:
                row = parse_row(cells)
            except (ValueError, TypeError) as exc:  # a cell edited by hand, a line from another file
                raise InputError(f"{self.path} line {line}: {exc}; the file cannot be resumed as it is") from None
            key = (row.get("mission"), row.get("controller"), row.get("flight"))
            if key in seen:  # a resume never writes a row twice: the file was concatenated or edited
                raise InputError(
                    f"{self.path} line {line}: mission {key[0]}, controller {key[1]}, flight {key[2]} is already on "
                    f"line {seen[key]}; remove the duplicate rows (they would be counted twice)"
                )
            seen[key] = line
            rows.append(row)
        return rows

    def done_keys(self) -> set[tuple[str, str, int]]:
        """(mission, controller, flight) of the rows already in the file (InputError: a duplicate or a bad cell)."""
        return {(r["mission"], r["controller"], r["flight"]) for r in self.read_rows()}

    def open(self, resume: bool) -> None:
        """Open for appending (``resume``: after the rows on disk) or anew with the header."""
        if resume and self.header_of_existing() is not None:
            self._drop_cut_line()
            self._fh = open(self.path, "a", encoding="utf-8", newline="")
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "w", encoding="utf-8", newline="")
        csv.writer(self._fh, lineterminator="\n").writerow(self.columns)
        self._sync()

    def append(self, rows: Iterable[dict[str, Any]]) -> None:
        """Write the rows, flush and sync."""
        w = csv.writer(self._fh, lineterminator="\n")
        for r in rows:
            w.writerow([format_cell(r.get(c)) for c in self.columns])
        self._sync()

    def _sync(self) -> None:
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def finish(self, order: dict[tuple[str, str], int]) -> list[dict[str, Any]]:
        """Rewrite the file sorted by ``order[(mission, controller)]`` then flight (atomically); the rows."""
        self.close()
        rows = self.read_rows()
        rows.sort(key=lambda r: (order.get((r["mission"], r["controller"]), len(order)), r["flight"]))
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(self.columns)
            for r in rows:
                w.writerow([format_cell(r.get(c)) for c in self.columns])
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.path)
        return rows


# ---- statistics --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ControllerStats:
    """The summary of one controller on one mission over the campaign's flights."""

    mission: str
    controller: str
    flights: int
    outcomes: dict[str, int]  #: count per outcome (:data:`~gameflight.sim.metrics.OUTCOMES`)
    success_rate: float  #: fraction ``tracked``
    success_ci95: tuple[float, float]  #: Wilson score interval, 95 %
    #: empirical quantiles (inverted CDF, no interpolation) of the max error in the window, m; a flight not
    #: flown to its end counts as an infinite error
    max_error_p50_m: float
    max_error_p95_m: float
    max_error_p99_m: float
    worst: tuple[dict[str, Any], ...] = field(default=())  #: the worst rows (by outcome, then max error)

    def as_dict(self) -> dict[str, Any]:
        return {
            "mission": self.mission,
            "controller": self.controller,
            "flights": self.flights,
            "outcomes": dict(self.outcomes),
            "success_rate": self.success_rate,
            "success_ci95": list(self.success_ci95),
            "max_error_p50_m": self.max_error_p50_m,
            "max_error_p95_m": self.max_error_p95_m,
            "max_error_p99_m": self.max_error_p99_m,
            "worst": [dict(r) for r in self.worst],
        }


#: how bad an outcome is, for picking the worst flights (lower: worse)
_SEVERITY = {"diverged": 0, "failsafe: too far": 1, "failsafe: hover estimate": 1, "degraded": 2, "tracked": 3}


def _max_error(row: dict[str, Any]) -> float:
    v = row.get("max_error_m")
    return math.inf if v is None or not math.isfinite(v) else float(v)


def summarize(rows: Sequence[dict[str, Any]], campaign: Campaign, worst: int = 3) -> list[ControllerStats]:
    """One :class:`ControllerStats` per mission and controller of ``campaign`` (its order), over the rows of
    flights ``0 .. campaign.flights - 1``."""
    out = []
    for mission in campaign.mission_configs:
        for controller in campaign.controllers:
            mine = [
                r
                for r in rows
                if r["mission"] == mission.name and r["controller"] == controller and r["flight"] < campaign.flights
            ]
            n = len(mine)
            counts = {o: sum(1 for r in mine if r["outcome"] == o) for o in OUTCOMES}
            ok = counts["tracked"]
            errors = np.array([_max_error(r) for r in mine]) if mine else np.array([math.nan])

            def q(p, errors=errors, n=n):
                return float(np.percentile(errors, p, method="inverted_cdf")) if n else math.nan

            ranked = sorted(mine, key=lambda r: (_SEVERITY.get(r["outcome"], 0), -_max_error(r), r["flight"]))
            out.append(
                ControllerStats(
                    mission=mission.name,
                    controller=controller,
                    flights=n,
                    outcomes=counts,
                    success_rate=ok / n if n else math.nan,
                    success_ci95=wilson_interval(ok, n),
                    max_error_p50_m=q(50),
                    max_error_p95_m=q(95),
                    max_error_p99_m=q(99),
                    worst=tuple(ranked[:worst]),
                )
            )
    return out


# ---- what the figures draw -----------------------------------------------------------------------------
def _label(campaign: Campaign, mission: str, controller: str) -> str:
    return controller if len(campaign.mission_configs) == 1 else f"{mission}: {controller}"


def _groups(rows: Sequence[dict[str, Any]], campaign: Campaign):
    for mission in campaign.mission_configs:
        for controller in campaign.controllers:
            mine = [
                r
                for r in rows
                if r["mission"] == mission.name and r["controller"] == controller and r["flight"] < campaign.flights
            ]
            yield _label(campaign, mission.name, controller), mine


def error_cdfs(rows: Sequence[dict[str, Any]], campaign: Campaign) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per controller (and mission): (max errors sorted, m; cumulative fraction k/n)."""
    out = {}
    for label, mine in _groups(rows, campaign):
        err = np.sort(np.array([_max_error(r) for r in mine], dtype=float))
        out[label] = (err, np.arange(1, len(err) + 1) / max(len(err), 1))
    return out


def error_by_parameter(
    rows: Sequence[dict[str, Any]], campaign: Campaign, bins: int = 8
) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Per drawn quantity, per controller: (bin centres, median max error per bin, m).

    The bins hold equal numbers of worlds (quantiles of the drawn values; a quantity with at most ``bins``
    distinct values gets one bin per value), the same for every controller; a centre is the median value drawn
    in its bin. A flight not flown to its end counts as an infinite error (the median stays finite while fewer
    than half of a bin's flights are).
    """
    out: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    groups = list(_groups(rows, campaign))
    for q in campaign.uncertain.drawn():
        out[q.key] = {}
        for label, mine in groups:
            x = np.array([r[q.key] for r in mine], float)
            err = np.array([_max_error(r) for r in mine], float)
            if len(x) == 0:
                out[q.key][label] = (np.array([]), np.array([]))
                continue
            values = np.unique(x)
            if len(values) <= bins:
                index = np.searchsorted(values, x)
                nbin = len(values)
            else:
                edges = np.quantile(x, np.linspace(0.0, 1.0, bins + 1))
                index = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)
                nbin = bins
            keep = [b for b in range(nbin) if np.any(index == b)]
            centres = np.array([np.median(x[index == b]) for b in keep])
            medians = np.array([np.median(err[index == b]) for b in keep])
            out[q.key][label] = (centres, medians)
    return out


def outcome_counts(stats: Sequence[ControllerStats], campaign: Campaign) -> dict[str, dict[str, int]]:
    """Per controller (and mission): the count of each outcome."""
    return {_label(campaign, s.mission, s.controller): dict(s.outcomes) for s in stats}
