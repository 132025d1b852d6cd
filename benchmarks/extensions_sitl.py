"""The game's extensions (integral action, rate-loop-lag model) in the in-process SITL: issue 9, items 2 and 3.

Run:  .venv/bin/python benchmarks/extensions_sitl.py [--mission missions/viviani.yaml] [--lag 0.04]

Max position error over [6, 14] s (cm) of the Viviani mission, one row per plant condition, one
column per game: the paper's (no extension), + integral, + lag-aware, both. Every flight is
:func:`gameflight.sim.flight.simulate` with the mission's ``sitl`` section changed as the row says:

- ``rate_time_constant_s`` = LAG (a first-order body-rate lag in the plant);
- a thrust bias equal to a hover-throttle mismatch of 0.35 (vehicle file) against 0.5 (true):
  the flyer sends ``0.35 tau / g`` and gets ``g (0.35 tau / g) / 0.5 = 0.7 tau``, i.e. at hover
  ``tau_D = (0.35 / 0.5 - 1) g = -0.3 g = -2.943 m/s^2`` (constant additive, eq. 1b);
- drag D = diag(0.5, 0.5, 0.2) 1/s on the air-relative velocity and a 1.2 m/s wind along x.

The last block flies missions/viviani_experiment.yaml (alpha 5e-4, beta 1e-3, a = 0.75) with a
33 ms rate lag, perfect state, with and without the lag model.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from gameflight.config.disturbance import DisturbanceConfig, DragConfig, WindConfig
from gameflight.config.mission import IntegralSpec, load_mission
from gameflight.config.vehicle import RateLoop
from gameflight.errors import FlightAborted, GameflightError
from gameflight.planner import plan
from gameflight.sim.flight import simulate
from gameflight.sim.world import make_controller

ROOT = Path(__file__).resolve().parents[1]
HOVER_FILE, HOVER_TRUE = 0.35, 0.5
GAMES = (("paper", False, False), ("+ integral", True, False), ("+ lag-aware", False, True), ("both", True, True))


def thrust_bias_m_s2(g: float) -> float:
    """tau_D of a hover-throttle mismatch (module docstring), m/s^2."""
    return (HOVER_FILE / HOVER_TRUE - 1.0) * g


def with_game_model(mission, weight: float | None, limit: float | None, model_lag: float | None):
    """The mission with the integral's weight / limit and the vehicle's rate_loop time constant replaced."""
    game = mission.game
    if weight is not None or limit is not None:
        spec = IntegralSpec(
            weight=weight if weight is not None else IntegralSpec().weight,
            limit_m_s=limit if limit is not None else IntegralSpec().limit_m_s,
        )
        game = game.model_copy(update={"integral": spec})
    vehicle = mission.vehicle_config
    if model_lag is not None:
        loop = RateLoop(time_constant_s=(model_lag, model_lag, model_lag))
        vehicle = vehicle.model_copy(update={"rate_loop": loop})
    return mission.model_copy(update={"game": game, "vehicle_config": vehicle})


def fly(mission, sitl, integral: bool, lag: bool, window=(6.0, 14.0)) -> tuple[float, str]:
    """(max error over the window in m, or inf; a note) of one flight."""
    m = mission.with_extensions(integral=integral, rate_lag=lag)
    try:
        sched = plan(m)
    except GameflightError as exc:
        return math.inf, f"not planned: {exc}"
    try:
        r = simulate(m, sched, make_controller("game", sched, m), sitl=sitl)
    except FlightAborted as exc:
        return math.inf, f"aborted: {exc}"
    s = r.summary(window=window)
    return s.max_error_m, "" if math.isfinite(s.max_error_m) else "diverged"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(ROOT / "missions" / "viviani.yaml"))
    ap.add_argument("--lag", type=float, default=0.04, help="plant rate-loop time constant, s")
    ap.add_argument("--weight", type=float, default=None, help="game.integral.weight (default: the mission's)")
    ap.add_argument("--limit", type=float, default=None, help="game.integral.limit_m_s (default: the mission's)")
    ap.add_argument(
        "--model-lag",
        default="plant",
        help="rate-loop time constant the lag-aware game models, s: 'plant' (= --lag, an identified vehicle), "
        "'vehicle' (the vehicle file's rate_loop) or a number",
    )
    args = ap.parse_args()
    model_lag = {"plant": args.lag, "vehicle": None}.get(args.model_lag)
    if model_lag is None and args.model_lag != "vehicle":
        model_lag = float(args.model_lag)
    mission = with_game_model(load_mission(args.mission), args.weight, args.limit, model_lag)
    print(f"integral {mission.game.integral or IntegralSpec()}; lag model {mission.vehicle_config.rate_loop}")
    base = mission.sitl
    bias = thrust_bias_m_s2(mission.g)
    plant_lag = base.plant.model_copy(update={"rate_time_constant_s": args.lag})
    drag_wind = {"drag": DragConfig(d_per_s=(0.5, 0.5, 0.2)), "wind": WindConfig(velocity_m_s=(1.2, 0.0, 0.0))}
    rows = {
        "ideal plant": base,
        f"lag {args.lag * 1e3:g} ms": base.model_copy(update={"plant": plant_lag}),
        f"lag {args.lag * 1e3:g} ms + thrust bias {bias:.3f} m/s^2": base.model_copy(
            update={"plant": plant_lag, "disturbance": DisturbanceConfig(thrust_bias_m_s2=bias)}
        ),
        "lag + drag diag(0.5, 0.5, 0.2) + wind 1.2 m/s": base.model_copy(
            update={"plant": plant_lag, "disturbance": DisturbanceConfig(**drag_wind)}
        ),
        "lag + thrust bias + drag + wind": base.model_copy(
            update={"plant": plant_lag, "disturbance": DisturbanceConfig(thrust_bias_m_s2=bias, **drag_wind)}
        ),
    }
    t0 = time.perf_counter()
    print(
        f"mission {mission.name} (alpha {mission.game.alpha:g}, beta {mission.game.beta:g}); "
        f"max position error over [6, 14] s, cm"
    )
    print("| plant | " + " | ".join(g[0] for g in GAMES) + " |")
    print("|---" * (len(GAMES) + 1) + "|")
    for label, sitl in rows.items():
        cells = []
        for _, integral, lag in GAMES:
            err, note = fly(mission, sitl, integral, lag)
            cells.append(f"{err * 100:.3f}" if math.isfinite(err) else (note or "inf"))
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)

    for exp_lag in (0.033, 0.064):
        exp = with_game_model(load_mission(ROOT / "missions" / "viviani_experiment.yaml"), None, None, exp_lag)
        clean = exp.sitl.model_copy(
            update={
                "sensors": type(exp.sitl.sensors)(),
                "plant": exp.sitl.plant.model_copy(update={"rate_time_constant_s": exp_lag}),
            }
        )
        print(
            f"\n{exp.name} (alpha {exp.game.alpha:g}, beta {exp.game.beta:g}), {exp_lag * 1e3:g} ms rate lag "
            "(modelled exactly), perfect state, max error over [4, t_end - 2] s:"
        )
        for name, lag in (("paper game", False), ("lag-aware", True)):
            err, note = fly(exp, clean, False, lag, window=(4.0, None))
            print(f"  {name}: " + (f"{err * 100:.3f} cm" if math.isfinite(err) else note), flush=True)
    print(f"\n({time.perf_counter() - t0:.1f} s wall)")


if __name__ == "__main__":
    main()
