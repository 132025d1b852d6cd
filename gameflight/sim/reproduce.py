"""Reproduce the paper's section V in SITL: the figures and numbers of docs/paper-reproduction.md
and the comparison table of docs/controllers.md.

Run:  .venv/bin/python -m gameflight.cli.reproduce [OUTDIR]   (default docs/figures)

:func:`reproduce` writes PNG figures and returns Markdown tables (the numbers
quoted in the docs), handing each piece to ``on_text`` as soon as it is known;
it prints nothing. Section V is the paper's game: every mission is flown with the extensions
beyond the paper (game.integral, game.rate_lag) switched off explicitly, whatever its file says.
Glue only: every number comes from
:func:`gameflight.sim.flight.simulate` and :mod:`gameflight.sim.metrics`.
"""

from __future__ import annotations

import math
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Optional

import numpy as np

from gameflight.config.mission import load_mission
from gameflight.config.shipped import shipped_root
from gameflight.config.sitl import SensorConfig
from gameflight.planner import plan
from gameflight.report import format_beta
from gameflight.report.flight_plots import plot_error_comparison, plot_flight, plot_sweep
from gameflight.sim.flight import simulate
from gameflight.sim.sweep import SweepSpec, run_sweep
from gameflight.sim.world import make_controller

__all__ = ["reproduce", "DEFAULT_OUTDIR"]

ROOT = Path(__file__).resolve().parents[2]
#: the shipped missions (the source tree's missions/, or the wheel's package data)
MISSIONS = (shipped_root() or ROOT) / "missions"
#: the figures: the checkout's docs/figures, else (an installed package) ./figures
DEFAULT_OUTDIR = ROOT / "docs" / "figures" if (ROOT / "docs").is_dir() else Path("figures")


def _row(label, s) -> str:
    conv = f"{s.convergence_time_s:.2f}" if s.convergence_time_s is not None else "never"
    return (
        f"| {label} | {s.ise_m2s:.4f} | {s.effort:.4g} | {s.rms_error_m * 100:.3f} | {s.max_error_m * 100:.3f} | "
        f"{s.max_yaw_error_deg:.4f} | {conv} | {s.saturation_time_s:.3f} |"
    )


HEADER = (
    "| case | ISE (m^2 s) | effort | RMS err (cm) | max err (cm) | max yaw err (deg) "
    "| convergence (s) | saturated (s) |\n"
    "|---|---|---|---|---|---|---|---|"
)


def _paper(path: Path):
    """A shipped mission with the game's extensions off: the paper's 10-state game of section V."""
    return load_mission(path).with_extensions(integral=False, rate_lag=False)


def _plot_sweep_as(rows, names: dict) -> None:
    """Draw a sweep's figures and keep them under the names the docs use (nothing else is left behind)."""
    with tempfile.TemporaryDirectory() as tmp:
        plot_sweep(rows, Path(tmp))
        for produced, target in names.items():
            shutil.copyfile(Path(tmp) / produced, target)


def reproduce(outdir: str | Path = DEFAULT_OUTDIR, on_text: Optional[Callable[[str], None]] = None) -> str:
    """Fly section V's cases, write the figures to ``outdir`` and return the Markdown report.

    ``on_text(block)`` is called with each block of the report (a line or a few, no
    trailing newline) as soon as it is computed; the return value is those blocks
    joined by newlines.
    """
    blocks: list[str] = []

    def emit(block: str) -> None:
        blocks.append(block)
        if on_text is not None:
            on_text(block)

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    win = (6.0, 14.0)

    # ---- case 1: no disturbance, beta = inf (Figs. 3-4)
    m1 = _paper(MISSIONS / "viviani.yaml")
    emit("## Case 1: no disturbance, beta = inf, window [6, 14] s\n")
    emit(HEADER)
    res1 = []
    for a in (0.01, 1.0):
        m = m1.with_game(a, math.inf)
        r = simulate(m, plan(m))
        res1.append(r)
        emit(_row(f"alpha = {a:g}", r.summary(window=win)))
    plot_flight(res1[0], out / "case1_alpha0.01.png", window=win)
    plot_error_comparison(
        res1,
        ["alpha = 0.01", "alpha = 1"],
        out / "fig4_alpha.png",
        title="Case 1 (no disturbance, beta = inf): effect of alpha",
    )

    # ---- Fig. 5: Pareto front over alpha
    alphas = tuple(float(a) for a in np.logspace(-3, 1, 9))
    rows = run_sweep(
        SweepSpec(mission_path=str(MISSIONS / "viviani.yaml"), alphas=alphas, betas=(math.inf,), paper_game=True),
        workers=2,
    )
    _plot_sweep_as(rows, {"pareto.png": out / "fig5_pareto.png"})
    emit("\n## Fig. 5: Pareto front (no disturbance, beta = inf, whole flight)\n")
    emit("| alpha | ISE (m^2 s) | effort |\n|---|---|---|")
    for r in rows:
        emit(f"| {r['alpha']:.4g} | {r['ise_m2s']:.4f} | {r['effort']:.4g} |")

    # ---- case 2: drag + 10 % rate bias (Figs. 6-7)
    m2 = _paper(MISSIONS / "viviani_drag.yaml")
    emit("\n## Case 2: drag + 10 % body-rate bias, window [6, 14] s\n")
    emit(HEADER)
    res2, labels2 = [], []
    for a, b in ((1.0, math.inf), (1.0, 10.0), (1.0, 2.0), (1.0, 1.1), (0.0005, math.inf), (0.0005, 0.001)):
        m = m2.with_game(a, b)
        r = simulate(m, plan(m))
        res2.append(r)
        labels2.append(f"alpha = {a:g}, beta = {format_beta(b)}")
        emit(_row(labels2[-1], r.summary(window=win)))
    m = m1.with_game(1.0, math.inf)
    r = simulate(m, plan(m))
    emit(_row("alpha = 1, beta = inf, no disturbance (reference)", r.summary(window=win)))
    pick = [0, 3, 5]
    plot_error_comparison(
        [res2[i] for i in pick],
        [labels2[i] for i in pick],
        out / "fig7_alpha_beta.png",
        title="Case 2 (drag + 10 % rate bias): effect of alpha and beta",
    )
    plot_flight(res2[5], out / "case2_alpha0.0005_beta0.001.png", window=win)
    plot_flight(res2[0], out / "case2_alpha1_betainf.png", window=win)
    grid = run_sweep(
        SweepSpec(
            mission_path=str(MISSIONS / "viviani_drag.yaml"),
            alphas=tuple(float(a) for a in np.logspace(-3.3, 0, 7)),
            betas=(math.inf,) + tuple(float(b) for b in np.logspace(-3, 1, 6)),
            window_s=win,
            paper_game=True,
        ),
        workers=2,
    )
    _plot_sweep_as(
        grid, {"alpha_beta.png": out / "fig6_alpha_beta_map.png", "pareto.png": out / "fig6_pareto_disturbed.png"}
    )

    # ---- experiment (section V.B in SITL)
    m3 = _paper(MISSIONS / "viviani_experiment.yaml")
    s3 = plan(m3)
    emit("\n## Experiment mission in SITL (a = 0.75, drag, mocap-like sensors), window [4, t_end - 2] s\n")
    emit(HEADER)
    r3 = simulate(m3, s3)
    emit(_row("game, sensors as in the mission", r3.summary(window=(4.0, None))))
    clean = m3.sitl.model_copy(update={"sensors": type(m3.sitl.sensors)()})
    r3c = simulate(m3, s3, sitl=clean)
    emit(_row("game, perfect state", r3c.summary(window=(4.0, None))))
    emit(f"(initial error {r3.position_error[0]:.3f} m)")
    emit("\n## Experiment mission: sensitivity to the pose feed (240 Hz, 5 ms latency, Savitzky-Golay velocity)\n")
    emit(HEADER)
    for noise in (0.0, 0.0002, 0.0005, 0.001):
        sens = SensorConfig(pose_noise_m=noise, attitude_noise_rad=noise, latency_s=0.005, velocity_from_pose=True)
        r = simulate(m3, s3, sitl=m3.sitl.model_copy(update={"sensors": sens}))
        emit(_row(f"noise {noise * 1e3:g} mm / {noise * 1e3:g} mrad", r.summary(window=(4.0, None))))
    plot_flight(r3, out / "experiment_sitl.png", window=r3.summary(window=(4.0, None)).window_s)

    seeds = range(10)
    stats = []
    for seed in seeds:
        r = simulate(m3, s3, sitl=m3.sitl.model_copy(update={"seed": seed}))
        stats.append(r.summary(window=(4.0, None)))
    mx = np.array([x.max_error_m for x in stats]) * 100
    yw = np.array([x.max_yaw_error_deg for x in stats])
    emit(
        f"\nOver seeds 0-9 (mission sensors): max position error {mx.min():.2f} to {mx.max():.2f} cm "
        f"(mean {mx.mean():.2f}); "
        f"max yaw error {yw.min():.3f} to {yw.max():.3f} deg (mean {yw.mean():.3f})"
    )

    # ---- controllers (docs/controllers.md)
    emit("\n## Controllers on the same plant, window [6, 14] s (experiment: [4, t_end - 2] s)\n")
    emit(HEADER)
    for mf, w in (("viviani.yaml", win), ("viviani_drag.yaml", win), ("viviani_experiment.yaml", (4.0, None))):
        m = _paper(MISSIONS / mf)
        s = plan(m)
        for c in ("game", "geometric", "cascade"):
            r = simulate(m, s, make_controller(c, s, m))
            emit(_row(f"{m.name}: {c}", r.summary(window=w)))
    # internal dynamics (the paper's future work): a 30 ms body-rate lag and a 20 ms thrust lag
    emit("\n## Internal dynamics: body-rate lag 30 ms, thrust lag 20 ms (case 2 mission), window [6, 14] s\n")
    emit(HEADER)
    lagged = m2.sitl.model_copy(
        update={
            "plant": m2.sitl.plant.model_copy(update={"rate_time_constant_s": 0.03, "thrust_time_constant_s": 0.02})
        }
    )
    s2 = plan(m2)
    for c in ("game", "geometric", "cascade"):
        r = simulate(m2, s2, make_controller(c, s2, m2), sitl=lagged)
        emit(_row(f"{c}, lagged", r.summary(window=win)))
    emit(f"\n(all of the above in {time.perf_counter() - t0:.1f} s wall)")
    return "\n".join(blocks)
