"""Parameter sweeps: many SITL flights over alpha x beta (x seeds) in parallel processes.

Each (alpha, beta) pair is planned once in a worker process and its seeds are
flown as one batch of the SITL engine (:func:`gameflight.sim.batch.simulate_batch`);
a pair for which the game has no saddle point (the Riccati solution escapes) gives
rows with status ``no saddle point`` instead of scores. Rows are plain dicts (one
per flight) with the :class:`~gameflight.sim.metrics.FlightSummary` fields, so they
go straight to CSV and to the figures of :mod:`gameflight.report.flight_plots`.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from gameflight.config.mission import load_mission
from gameflight.errors import GameEscapeError, SampledLoopUnstable
from gameflight.planner import plan
from gameflight.sim.batch import simulate_batch

__all__ = ["SweepSpec", "run_sweep", "fly_pair", "write_sweep_csv", "SWEEP_COLUMNS"]

SWEEP_COLUMNS = (
    "alpha",
    "beta",
    "seed",
    "controller",
    "disturbance",
    "status",
    "ise_m2s",
    "effort",
    "rms_error_m",
    "max_error_m",
    "max_yaw_error_deg",
    "convergence_time_s",
    "saturation_time_s",
    "final_error_m",
    "plan_time_s",
    "wall_time_s",
)


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep: a mission file, the alpha and beta values, the seeds, the disturbance and controller."""

    mission_path: str
    alphas: tuple[float, ...]
    betas: tuple[float, ...]
    seeds: tuple[int, ...] = (0,)
    disturbance: Optional[str] = None  #: a preset name overriding the mission's, or None
    controller: str = "game"
    window_s: Optional[tuple[float, Optional[float]]] = None
    #: fly the paper's 10-state game whatever the mission's game.integral / game.rate_lag say (section V)
    paper_game: bool = False

    @property
    def pairs(self) -> list[tuple[float, float]]:
        return [(a, b) for a in self.alphas for b in self.betas]

    @property
    def size(self) -> int:
        return len(self.pairs) * len(self.seeds)


_MISSIONS: dict = {}


def _mission(path: str):
    if path not in _MISSIONS:
        _MISSIONS[path] = load_mission(path)
    return _MISSIONS[path]


def fly_pair(spec: SweepSpec, alpha: float, beta: float) -> list[dict]:
    """Plan one (alpha, beta) and fly it for every seed of the spec; one row per flight.

    A top-level function, so worker processes can run it (it pickles by name).
    """
    base = {"alpha": alpha, "beta": beta, "controller": spec.controller}
    mission = _mission(spec.mission_path).with_game(alpha, beta)
    if spec.paper_game:
        mission = mission.with_extensions(integral=False, rate_lag=False)
    t0 = time.perf_counter()
    try:
        schedule = plan(mission)
    except GameEscapeError:
        return [dict(base, seed=s, status="no saddle point", disturbance=spec.disturbance or "") for s in spec.seeds]
    except SampledLoopUnstable:
        return [dict(base, seed=s, status="unstable at rate", disturbance=spec.disturbance or "") for s in spec.seeds]
    plan_time = time.perf_counter() - t0
    update = {"disturbance": spec.disturbance} if spec.disturbance is not None else {}
    sitls = [mission.sitl.model_copy(update=dict(update, seed=seed)) for seed in spec.seeds]
    w0 = time.perf_counter()
    results = simulate_batch(mission, schedule, sitls, spec.controller, aborted="keep")
    wall_each = (time.perf_counter() - w0) / len(sitls)
    rows = []
    for seed, result in zip(spec.seeds, results):
        if "aborted" in result.meta:
            rows.append(
                dict(base, seed=seed, status="diverged", disturbance=spec.disturbance or "", plan_time_s=plan_time)
            )
            continue
        s = result.summary(window=spec.window_s)
        row = dict(base, seed=seed, status="ok", disturbance=result.meta["disturbance"])
        row.update({k: v for k, v in s.as_dict().items() if k in SWEEP_COLUMNS})
        row["plan_time_s"] = plan_time
        row["wall_time_s"] = wall_each + (plan_time if seed == spec.seeds[0] else 0.0)
        rows.append(row)
    return rows


def run_sweep(
    spec: SweepSpec, *, workers: int = 2, progress: Optional[Callable[[int, int], None]] = None
) -> list[dict]:
    """Fly the whole grid; ``workers`` processes (1: in this process). Rows sorted by alpha, beta, seed."""
    rows: list[dict] = []
    total = spec.size
    if workers <= 1 or len(spec.pairs) == 1:
        for a, b in spec.pairs:
            rows.extend(fly_pair(spec, a, b))
            if progress:
                progress(len(rows), total)
    else:
        # load the mission once here: forked workers inherit it (and the modules imported above)
        _mission(spec.mission_path)
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(fly_pair, spec, a, b) for a, b in spec.pairs]
            for fut in as_completed(futures):
                rows.extend(fut.result())
                if progress:
                    progress(len(rows), total)
    rows.sort(key=lambda r: (r["alpha"], r["beta"], r["seed"]))
    return rows


def write_sweep_csv(rows: list[dict], path: str | Path) -> Path:
    """Write the rows as CSV with :data:`SWEEP_COLUMNS` (floats in repr; beta = inf written as inf)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(SWEEP_COLUMNS)
        for r in rows:
            cells = []
            for c in SWEEP_COLUMNS:
                v = r.get(c)
                if v is None:
                    cells.append("")
                elif isinstance(v, float):
                    cells.append("inf" if math.isinf(v) else repr(v))
                else:
                    cells.append(str(v))
            w.writerow(cells)
    return path
