"""Small campaign and mission files for the campaign tests: 4 s Viviani flights, a few worlds."""

from __future__ import annotations

from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]

#: a drawn world touching every part of the sitl section, light enough for fast flights (no sensor model:
#: the sensors need the mocap loop, which triples a flight's cost; one test turns them on)
UNCERTAIN = {
    "hover_throttle_error": {"kind": "normal", "mean": 0.0, "std": 0.05, "low": -0.15, "high": 0.15},
    "mass_error": {"kind": "uniform", "low": -0.05, "high": 0.05},
    "hover_sag_per_s": {"kind": "uniform", "low": 0.0, "high": 0.004},
    "rate_time_constant_s": {"kind": "log_uniform", "low": 0.01, "high": 0.05},
    "drag_xy_per_s": {"kind": "uniform", "low": 0.0, "high": 0.6},
    "drag_z_per_s": 0.2,
    "wind_speed_m_s": {"kind": "uniform", "low": 0.0, "high": 2.0},
    "wind_direction_deg": {"kind": "uniform", "low": 0.0, "high": 360.0},
    "gust_rms_m_s": {"kind": "choice", "values": [0.0, 0.3]},
    "initial_position_error_m": {"kind": "uniform", "low": 0.0, "high": 0.3},
    "initial_attitude_error_deg": {"kind": "uniform", "low": 0.0, "high": 10.0},
}


def write_mission(folder: Path, name: str = "short", horizon_s: float = 4.0) -> Path:
    """A Viviani mission of ``horizon_s`` seconds scored over [1, t_end - 2] s."""
    m = yaml.safe_load((ROOT / "missions" / "viviani.yaml").read_text())
    m["name"] = name
    m["horizon_s"] = horizon_s
    m["vehicle"] = str(ROOT / "configs" / "vehicles" / "quad_690g.yaml")
    m["sitl"]["metrics"] = {"window_s": [1.0, None]}
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(m, sort_keys=False))
    return path


def write_campaign(
    folder: Path,
    *,
    flights: int = 6,
    seed: int = 7,
    controllers=("game", "game_all"),
    uncertain: dict | None = None,
    batch_size: int = 2,
    name: str = "test_campaign",
    missions=("short.yaml",),
    extra: dict | None = None,
) -> Path:
    """A campaign file over the missions of :func:`write_mission` (written beside it)."""
    for m in missions:
        if not (folder / m).exists():
            write_mission(folder, Path(m).stem)
    c = {
        "version": 1,
        "name": name,
        "missions": list(missions),
        "controllers": list(controllers),
        "flights": flights,
        "seed": seed,
        "batch_size": batch_size,
        "uncertain": UNCERTAIN if uncertain is None else uncertain,
    }
    c.update(extra or {})
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(c, sort_keys=False))
    return path
