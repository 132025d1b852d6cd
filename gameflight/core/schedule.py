"""The gain schedule: what ``gameflight plan`` writes and every controller reads.

File format (``docs/schedule-format.md`` is the contract): an ``.npz`` with

- ``t`` (N,) float64, s, uniform grid from 0 to the horizon
- ``K`` (N, 4, 10) float64, gains such that ``u = -K e`` (e = X - X*, u = U - U*)
- ``x_nom`` (N, 10) float64, X* = [p (m), v (m/s), q (w, x, y, z)] in the paper's frames
  (world z up, body z along the thrust)
- ``u_nom`` (N, 4) float64, U* = [tau (m/s^2), wx, wy, wz (rad/s, body)]
- ``meta`` a 0-d unicode array holding a JSON object (format, version, alpha, beta,
  mission name and content hash, frames, units, rate, horizon, ...)
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gameflight.core.state import N_INPUT, N_STATE
from gameflight.errors import ScheduleError

__all__ = ["Schedule", "FORMAT_NAME", "FORMAT_VERSION"]

FORMAT_NAME = "gameflight-schedule"
FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class Schedule:
    """A gain schedule on a uniform time grid (see the module docstring for the layout)."""

    t: np.ndarray
    K: np.ndarray
    x_nom: np.ndarray
    u_nom: np.ndarray
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        n = self.t.shape[0]
        shapes = {"K": (n, N_INPUT, N_STATE), "x_nom": (n, N_STATE), "u_nom": (n, N_INPUT)}
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise ScheduleError(f"schedule array {name} has shape {getattr(self, name).shape}, expected {shape}")
        if n < 2:
            raise ScheduleError("a schedule needs at least two samples")
        dt = np.diff(self.t)
        if not np.all(dt > 0) or not np.allclose(dt, dt[0], rtol=1e-9, atol=1e-12):
            raise ScheduleError("schedule times must be strictly increasing and uniform")
        for name in ("t", "K", "x_nom", "u_nom"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ScheduleError(f"schedule array {name} holds NaN or Inf")

    # ---- geometry of the grid -------------------------------------------------
    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])

    @property
    def horizon(self) -> float:
        """Last time of the schedule, s."""
        return float(self.t[-1])

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.dt

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def index_weight(self, t: float) -> tuple[int, float]:
        """Interval index i and weight w in [0, 1] so that a value at t is (1-w) f[i] + w f[i+1].

        Times before 0 use the first sample, times past the horizon the last.
        """
        x = (t - self.t[0]) / self.dt
        if not x > 0.0:  # also NaN
            return 0, 0.0
        n1 = len(self) - 1
        if x >= n1:
            return n1 - 1, 1.0
        i = int(x)
        return i, x - i

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """K (4, 10), X* (10,), U* (4,) at time t, linearly interpolated (q* renormalised)."""
        i, w = self.index_weight(t)
        k = self.K[i] + w * (self.K[i + 1] - self.K[i])
        x = self.x_nom[i] + w * (self.x_nom[i + 1] - self.x_nom[i])
        x[6:10] /= np.linalg.norm(x[6:10])
        u = self.u_nom[i] + w * (self.u_nom[i + 1] - self.u_nom[i])
        return k, x, u

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """X* (N, 10) and U* (N, 4) at many times: :meth:`at` vectorised (linear, q* renormalised)."""
        x = (np.asarray(t, dtype=float) - self.t[0]) / self.dt
        n1 = len(self) - 1
        i = np.clip(np.floor(x).astype(int), 0, n1 - 1)
        w = np.clip(x - i, 0.0, 1.0)[:, None]
        xn = self.x_nom[i] + w * (self.x_nom[i + 1] - self.x_nom[i])
        xn[:, 6:10] /= np.linalg.norm(xn[:, 6:10], axis=1, keepdims=True)
        un = self.u_nom[i] + w * (self.u_nom[i + 1] - self.u_nom[i])
        return xn, un

    # ---- file I/O ---------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write the ``.npz`` atomically (a temporary file in the same folder, then a rename)."""
        path = Path(path)
        if path.suffix != ".npz":
            raise ScheduleError(f"{path}: a schedule file must end in .npz")
        meta = dict(self.meta)
        meta.setdefault("format", FORMAT_NAME)
        meta.setdefault("format_version", FORMAT_VERSION)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".npz.tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(
                    fh,
                    t=self.t,
                    K=self.K,
                    x_nom=self.x_nom,
                    u_nom=self.u_nom,
                    meta=np.array(json.dumps(meta, sort_keys=True)),
                )
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Schedule":
        """Read a schedule written by :meth:`save` (or any tool following docs/schedule-format.md)."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = [k for k in ("t", "K", "x_nom", "u_nom", "meta") if k not in data.files]
                if missing:
                    raise ScheduleError(f"{path}: not a gameflight schedule (missing {', '.join(missing)})")
                arrays = {k: np.array(data[k], dtype=float) for k in ("t", "K", "x_nom", "u_nom")}
                meta_raw = str(data["meta"][()])
        except FileNotFoundError:
            raise ScheduleError(f"{path}: no such schedule file") from None
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise ScheduleError(f"{path}: cannot read the schedule ({exc})") from None
        try:
            meta = json.loads(meta_raw)
        except json.JSONDecodeError as exc:
            raise ScheduleError(f"{path}: meta is not valid JSON ({exc})") from None
        if meta.get("format") != FORMAT_NAME:
            raise ScheduleError(f"{path}: meta.format is {meta.get('format')!r}, expected {FORMAT_NAME!r}")
        if meta.get("format_version") != FORMAT_VERSION:
            raise ScheduleError(
                f"{path}: schedule format version {meta.get('format_version')!r} is not supported (this gameflight reads {FORMAT_VERSION})"
            )
        return cls(meta=meta, **arrays)
