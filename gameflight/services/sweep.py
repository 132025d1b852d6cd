"""``gameflight sweep`` as a library call: fly a grid of alpha x beta (x seeds), write a CSV and figures.

The flights run in worker processes through :func:`gameflight.sim.sweep.run_sweep`
(its worker, :func:`gameflight.sim.sweep.fly_pair`, is a top-level function).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

from gameflight.config.mission import load_mission
from gameflight.errors import InputError
from gameflight.report.flight_plots import plot_sweep
from gameflight.sim.sweep import SweepSpec, run_sweep, write_sweep_csv

__all__ = ["SweepOutcome", "sweep_mission"]


@dataclass(frozen=True, eq=False)  # holds arrays and dicts: compared by identity
class SweepOutcome:
    """What :func:`sweep_mission` did: one row per flight, and the files written."""

    mission_name: str
    spec: SweepSpec
    #: one dict per flight, sorted by alpha, beta, seed: the :data:`~gameflight.sim.sweep.SWEEP_COLUMNS`
    #: (status ``ok``, ``no saddle point``, ``unstable at rate`` or ``diverged``)
    rows: tuple[dict[str, Any], ...]
    csv_path: Path  #: sweep.csv
    figures: tuple[Path, ...]  #: pareto.png, alpha_beta.png (those that could be drawn)

    @property
    def ok_rows(self) -> list[dict[str, Any]]:
        """The rows of the flights that were flown to the end."""
        return [r for r in self.rows if r["status"] == "ok"]

    def as_dict(self, rows: bool = False) -> dict[str, Any]:
        """The summary ``gameflight sweep --json`` prints (with the rows when ``rows``)."""
        ok = len(self.ok_rows)
        out: dict[str, Any] = {
            "mission": self.mission_name,
            "flights": len(self.rows),
            "ok": ok,
            "refused": len(self.rows) - ok,
            "csv_file": str(self.csv_path),
            "figures": [str(f) for f in self.figures],
            "wall_time_s": sum(r.get("wall_time_s", 0.0) for r in self.rows),
        }
        if rows:
            out["rows"] = list(self.rows)
        return out


def sweep_mission(
    mission_path: Path,
    *,
    alphas: Optional[Sequence[float]] = None,
    betas: Optional[Sequence[float]] = None,
    seeds: int = 1,
    disturbance: Optional[str] = None,
    controller: str = "game",
    output: Path = Path("sweep"),
    workers: int = 2,
    window: Optional[tuple[float, float]] = None,
    on_progress: Optional[Callable[[int, int], None]] = None,
) -> SweepOutcome:
    """Fly every (alpha, beta) of the grid for ``seeds`` seeds; write sweep.csv and the figures to ``output``.

    Parameters
    ----------
    mission_path : the mission YAML file.
    alphas, betas : the values (default: the mission's own); beta may be inf.
    seeds : flights per pair, seeds ``sitl.seed``, ``sitl.seed + 1``, ...
    disturbance : a preset name overriding the mission's disturbance.
    controller : game, geometric or cascade.
    output : folder for sweep.csv, pareto.png (Fig. 5) and alpha_beta.png (Figs. 6-7).
    workers : parallel worker processes (1: in this process).
    window : score window (start_s, end_s); default ``sitl.metrics.window_s``.
    on_progress : called as ``on_progress(flights_done, flights_total)``, once with 0 just before
        the flights, then as pairs finish.

    Raises :class:`~gameflight.errors.InputError` (exit 2) for bad options or mission.
    """
    m = load_mission(mission_path)
    alpha_list = list(alphas) if alphas else [m.game.alpha]
    beta_list = list(betas) if betas else [m.game.beta]
    if seeds < 1:
        raise InputError(f"--seeds {seeds}: at least 1")
    if workers < 1:
        raise InputError(f"--workers {workers}: at least 1")
    spec = SweepSpec(
        mission_path=m.source_path,  # the file found (a shipped mission named by name included)
        alphas=tuple(alpha_list),
        betas=tuple(beta_list),
        seeds=tuple(range(m.sitl.seed, m.sitl.seed + seeds)),
        disturbance=disturbance,
        controller=controller,
        window_s=tuple(window) if window is not None else None,
    )
    output.mkdir(parents=True, exist_ok=True)
    if on_progress is not None:
        on_progress(0, spec.size)
    rows = run_sweep(spec, workers=workers, progress=on_progress)
    csv_path = write_sweep_csv(rows, output / "sweep.csv")
    figures = plot_sweep(rows, output)
    return SweepOutcome(mission_name=m.name, spec=spec, rows=tuple(rows), csv_path=csv_path, figures=tuple(figures))
