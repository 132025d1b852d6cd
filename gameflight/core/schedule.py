"""The gain schedule: what ``gameflight plan`` writes and every controller reads.

File format (``docs/schedule-format.md`` is the contract): an ``.npz`` with

- ``t`` (N,) float64, s, uniform grid from 0 to the horizon
- ``K`` (N, 4, 10) float64, gains such that ``u = -K e`` (e = X - X*, u = U - U*)
- ``x_nom`` (N, 10) float64, X* = [p (m), v (m/s), q (w, x, y, z)] in the paper's frames
  (world z up, body z along the thrust)
- ``u_nom`` (N, 4) float64, U* = [tau (m/s^2), wx, wy, wz (rad/s, body)]
- ``meta`` a 0-d unicode array holding a JSON object (format, version, alpha, beta,
  mission name and content hash, frames, units, rate, horizon, ...)

Format version 2 (an augmented game, :mod:`gameflight.core.augment`) differs only in
``meta["augmentation"]`` (the blocks, weights and time constants), ``K`` of shape
(N, 4, n) with n = 10 + 3 per block, ``u_nom`` holding the command at zero error
(omega_c* = omega* + T omega*_dot with the lag block) and, with the lag block, an
extra array ``omega_nom`` (N, 3) = omega*, the nominal actual rates. A schedule
without augmentation is written as version 1, byte for byte as before.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gameflight.core.augment import Augmentation
from gameflight.core.state import N_INPUT, N_STATE
from gameflight.errors import ScheduleError

__all__ = ["Schedule", "FORMAT_NAME", "FORMAT_VERSION", "FORMAT_VERSION_AUGMENTED", "SUPPORTED_VERSIONS"]

FORMAT_NAME = "gameflight-schedule"
FORMAT_VERSION = 1  #: the paper's 10-state game (written whenever no augmentation is asked for)
FORMAT_VERSION_AUGMENTED = 2  #: meta["augmentation"], K (N, 4, n), optional omega_nom (N, 3)
SUPPORTED_VERSIONS = (FORMAT_VERSION, FORMAT_VERSION_AUGMENTED)


@dataclass(frozen=True, eq=False)
class Schedule:
    """A gain schedule on a uniform time grid (see the module docstring for the layout)."""

    t: np.ndarray
    K: np.ndarray
    x_nom: np.ndarray
    u_nom: np.ndarray
    meta: dict = field(default_factory=dict)
    omega_nom: np.ndarray | None = None  #: (N, 3) omega* (rad/s), only with the rate-lag block (version 2)

    def __post_init__(self):
        n = self.t.shape[0]
        aug = self._parse_augmentation()
        object.__setattr__(self, "_augmentation", aug)
        shapes = {"K": (n, N_INPUT, aug.n_state), "x_nom": (n, N_STATE), "u_nom": (n, N_INPUT)}
        if aug.rate_lag:
            if self.omega_nom is None:
                raise ScheduleError("a schedule with the rate_lag block needs the array omega_nom (N, 3)")
            shapes["omega_nom"] = (n, 3)
        elif self.omega_nom is not None:
            raise ScheduleError("omega_nom is only part of a schedule with the rate_lag block")
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise ScheduleError(f"schedule array {name} has shape {getattr(self, name).shape}, expected {shape}")
        if n < 2:
            raise ScheduleError("a schedule needs at least two samples")
        dt = np.diff(self.t)
        if not np.all(dt > 0) or not np.allclose(dt, dt[0], rtol=1e-9, atol=1e-12):
            raise ScheduleError("schedule times must be strictly increasing and uniform")
        for name in ("t", "K", "x_nom", "u_nom") + (("omega_nom",) if aug.rate_lag else ()):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ScheduleError(f"schedule array {name} holds NaN or Inf")

    def _parse_augmentation(self) -> Augmentation:
        version = self.meta.get("format_version")
        if "augmentation" not in self.meta:
            if version == FORMAT_VERSION_AUGMENTED:
                raise ScheduleError("a version-2 schedule needs meta.augmentation")
            return Augmentation()
        if version not in (None, FORMAT_VERSION_AUGMENTED):
            raise ScheduleError(f"meta.augmentation needs format_version {FORMAT_VERSION_AUGMENTED}, got {version!r}")
        try:
            return Augmentation.from_meta(self.meta["augmentation"])
        except (ValueError, TypeError, KeyError) as exc:
            raise ScheduleError(f"meta.augmentation is not valid ({exc})") from None

    @property
    def augmentation(self) -> Augmentation:
        """The augmented blocks (empty for a version-1 schedule: the paper's 10 states)."""
        return self._augmentation

    def omega_at(self, t: float) -> np.ndarray:
        """omega*(t) (3,), rad/s, linearly interpolated: the nominal actual rates (rate_lag block only)."""
        if self.omega_nom is None:
            raise ScheduleError("this schedule has no omega_nom (no rate_lag block)")
        i, w = self.index_weight(t)
        return self.omega_nom[i] + w * (self.omega_nom[i + 1] - self.omega_nom[i])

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
        """K (4, n), X* (10,), U* (4,) at time t, linearly interpolated (q* renormalised); n = 10 in version 1."""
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
        meta.setdefault(
            "format_version",
            FORMAT_VERSION if self.augmentation.empty and "augmentation" not in meta else FORMAT_VERSION_AUGMENTED,
        )
        extra = {} if self.omega_nom is None else {"omega_nom": self.omega_nom}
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
                    **extra,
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
    def load(cls, path: str | os.PathLike) -> Schedule:
        """Read a schedule written by :meth:`save` (or any tool following docs/schedule-format.md)."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = [k for k in ("t", "K", "x_nom", "u_nom", "meta") if k not in data.files]
                if missing:
                    raise ScheduleError(f"{path}: not a gameflight schedule (missing {', '.join(missing)})")
                arrays = {k: np.array(data[k], dtype=float) for k in ("t", "K", "x_nom", "u_nom")}
                if "omega_nom" in data.files:
                    arrays["omega_nom"] = np.array(data["omega_nom"], dtype=float)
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
        if meta.get("format_version") not in SUPPORTED_VERSIONS:
            raise ScheduleError(
                f"{path}: schedule format version {meta.get('format_version')!r} is not supported "
                f"(this gameflight reads {', '.join(map(str, SUPPORTED_VERSIONS))})"
            )
        try:
            return cls(meta=meta, **arrays)
        except ScheduleError as exc:
            raise ScheduleError(f"{path}: {exc}") from None
