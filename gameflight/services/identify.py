"""``gameflight identify``: fit a vehicle from a flight log and write a vehicle file (docs/analysis.md).

The fits are :mod:`gameflight.core.identify`'s; this gathers the samples from a
:class:`~gameflight.logs.record.FlightRecord` (any log :func:`~gameflight.logs.read_flight` reads):

- hover throttle and thrust curve: every sample in the air (armed, above the lowest height + ``min_height_m``,
  tilt below 60 deg, finite) where the thrust sent, the vertical acceleration and the tilt are known, the
  thrust held (zero-order hold) at the acceleration's times. The thrust curve's signal is the ULog's motor
  output (actuator_outputs) when there is one, else the thrust sent;
- rate loop, per axis: the measured rates' sample time, the command held on that grid, over the longest stretch
  in the air where the axis did not saturate (a clipped command is not what the rate loop was given).

The vehicle file written starts from ``base`` (a vehicle file: name, mass, limits) and replaces
``thrust.hover_throttle`` and ``rate_loop`` (time constants per axis, one delay: the median of the three);
the intervals and the thrust curve go in its comments and in the JSON result.
"""

from __future__ import annotations

import json
import math
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
import yaml

from gameflight.config.mission import load_vehicle
from gameflight.config.vehicle import Vehicle
from gameflight.core.identify import (
    HoverFit,
    ThrustCurveFit,
    fit_hover_throttle,
    fit_rate_lag,
    fit_thrust_curve,
)
from gameflight.errors import InputError
from gameflight.link.logfile import create_log
from gameflight.logs import read_flight
from gameflight.logs.record import FlightRecord, hold_interp
from gameflight.report.identify_plots import plot_identification

__all__ = ["IdentifyOutcome", "identify", "identify_record", "AXES"]

AXES = ("x (roll)", "y (pitch)", "z (yaw)")


@dataclass(eq=False)
class IdentifyOutcome:
    """What :func:`identify` found and wrote."""

    record: FlightRecord
    hover: Optional[HoverFit]
    curve: Optional[ThrustCurveFit]
    curve_signal: str  #: "motor output" or "thrust sent"
    rates: list  #: RateLagFit or None per axis
    vehicle: Optional[Vehicle] = None
    vehicle_path: Optional[Path] = None
    plot_path: Optional[Path] = None
    json_path: Optional[Path] = None
    notes: list = field(default_factory=list)

    def as_dict(self) -> dict:
        out: dict = {"log": str(self.record.path), "source": self.record.source, "notes": list(self.notes)}
        if self.hover is not None:
            out["hover_throttle"] = self.hover.hover_throttle.as_dict() | {
                "samples": self.hover.fit.n,
                "rms_m_s2": self.hover.fit.rms,
            }
        if self.curve is not None:
            out["thrust_curve"] = {
                "signal": self.curve_signal,
                "thr_mdl_fac": self.curve.thr_mdl_fac.as_dict(),
                "full_thrust_m_s2": self.curve.full_thrust_m_s2.as_dict(),
                "hover_signal": self.curve.hover_signal.as_dict(),
                "samples": self.curve.fit.n,
            }
        out["rate_loop"] = {ax: (f.as_dict() if f is not None else None) for ax, f in zip("xyz", self.rates)}
        for key, p in (("vehicle_file", self.vehicle_path), ("plot_file", self.plot_path)):
            if p is not None:
                out[key] = str(p)
        return out


def _airborne(record: FlightRecord, t: np.ndarray, min_height_m: float) -> np.ndarray:
    ok = np.ones(len(t), bool)
    if record.armed:
        ok &= np.any([(t >= iv.t0_s) & (t <= iv.t1_s) for iv in record.armed], axis=0)
    if record.in_air:  # the autopilot's land detector
        ok &= np.any([(t >= iv.t0_s) & (t <= iv.t1_s) for iv in record.in_air], axis=0)
    elif record.position is not None and len(record.position):
        z = record.position.at(t)[:, 2]
        z0 = float(np.nanmin(record.position.values[:, 2]))
        ok &= np.isfinite(z) & (z > z0 + min_height_m)
    return ok


def _longest_run(ok: np.ndarray) -> tuple[int, int]:
    best, start = (0, 0), None
    for k, v in enumerate(list(ok) + [False]):
        if v and start is None:
            start = k
        elif not v and start is not None:
            if k - start > best[1] - best[0]:
                best = (start, k)
            start = None
    return best


def _thrust_samples(record: FlightRecord, min_height_m: float):
    if record.thrust_sent is None or record.a_up is None or record.tilt_cos is None:
        return None
    t = record.a_up.t_s
    a = record.a_up.values
    thr = hold_interp(record.thrust_sent.t_s, record.thrust_sent.values, t)
    inside = (t >= record.thrust_sent.t_s[0]) & (t <= record.thrust_sent.t_s[-1])
    cos = record.tilt_cos.at(t)
    ok = inside & np.isfinite(a) & np.isfinite(thr) & np.isfinite(cos) & (cos > 0.5) & (thr > 0.02)
    ok &= _airborne(record, t, min_height_m)
    sig = None
    if record.motor_signal is not None and len(record.motor_signal) > 1:
        sig = hold_interp(record.motor_signal.t_s, record.motor_signal.values, t)
        ok &= np.isfinite(sig) & (t >= record.motor_signal.t_s[0]) & (sig > 0.02)
    return t[ok], a[ok], thr[ok], cos[ok], (sig[ok] if sig is not None else None)


def identify_record(record: FlightRecord, *, min_height_m: float = 0.2, max_delay_s: float = 0.1) -> IdentifyOutcome:
    """The three fits on a record (module docstring); a fit the log cannot carry is None, with a note why."""
    notes: list = []
    hover = curve = None
    signal_name = "thrust sent"
    samples = _thrust_samples(record, min_height_m)
    if samples is None or len(samples[0]) < 20:
        notes.append("hover throttle / thrust curve: the log lacks thrust sent, vertical acceleration or attitude")
    else:
        _, a, thr, cos, sig = samples
        g = record.g_m_s2
        hover = fit_hover_throttle(thr * cos, a, g)
        s = sig if sig is not None else thr
        signal_name = "motor output" if sig is not None else "thrust sent"
        if float(np.ptp(s)) < 0.02:
            notes.append(f"thrust curve: the {signal_name} spans only {np.ptp(s):.3f} (need >= 0.02): not fitted")
        else:
            curve = fit_thrust_curve(s, (a + g) / cos, g)
    rates: list = [None, None, None]
    if record.rates_cmd is None or record.rates_meas is None or len(record.rates_meas) < 50:
        notes.append("rate loop: the log lacks commanded or measured body rates")
    else:
        tm = record.rates_meas.t_s
        ts = float(np.median(np.diff(tm)))
        lo, hi = max(tm[0], record.rates_cmd.t_s[0]), min(tm[-1], record.rates_cmd.t_s[-1])
        if float(np.std(np.diff(tm))) < 0.01 * ts:  # uniform already (sitl): the measurement's own samples
            grid = tm[(tm >= lo) & (tm <= hi)]
        else:
            grid = np.arange(lo, hi, ts)
        y_all = record.rates_meas.at(grid)
        # the command in force at each sample (a command stamped at the sample's own time counts: tolerance)
        u_all = hold_interp(record.rates_cmd.t_s, record.rates_cmd.values, grid + 1e-6 * ts)
        air = _airborne(record, grid, 0.0) if record.source == "ulog" else np.ones(len(grid), bool)
        for i in range(3):
            ok = air & np.isfinite(y_all[:, i]) & np.isfinite(u_all[:, i])
            if record.saturation is not None:
                names = record.saturation_names
                col = names.index(f"rate_{'xyz'[i]}") if f"rate_{'xyz'[i]}" in names else None
                flags = record.saturation.values
                sat = flags[:, col] if col is not None else flags.reshape(len(flags), -1).max(axis=1)
                ok &= hold_interp(record.saturation.t_s, sat, grid + 1e-6 * ts) < 0.5
            a0, a1 = _longest_run(ok)
            try:
                rates[i] = fit_rate_lag(u_all[a0:a1, i], y_all[a0:a1, i], ts, max_delay_s=max_delay_s)
            except ValueError as exc:
                notes.append(f"rate loop about {AXES[i]}: {exc}")
        if ts > 0.01:
            notes.append(
                f"rate loop: measured rates every {ts * 1e3:.0f} ms; a lag of a few tens of ms and a delay of a few ms "
                "cannot be told apart at this rate (PX4: SDLOG_PROFILE high rate, bit 4)"
            )
    return IdentifyOutcome(record, hover, curve, signal_name, rates, notes=notes + list(record.notes))


#: a fit is written to the vehicle file only when its 95 % interval's half-width is below this fraction of its value
MAX_RELATIVE_HALF_WIDTH = 0.25


def determined(est, low: float, high: float) -> bool:
    """Whether an Estimate is physical (within [low, high]) and tight (:data:`MAX_RELATIVE_HALF_WIDTH`)."""
    v = est.value
    return bool(np.isfinite(v) and low < v < high and est.half_width <= MAX_RELATIVE_HALF_WIDTH * abs(v))


def rate_fit_determined(fit) -> bool:
    """A rate-loop fit worth writing: T tight (:func:`determined`) and resolvable at the sample time (T >= Ts / 2),
    a gain near one (0.5..2: the loop follows its command), the delay inside the searched range."""
    return (
        determined(fit.time_constant_s, 0.0, 2.0)
        and fit.time_constant_s.value >= 0.5 * fit.ts_s
        and 0.5 <= fit.gain.value <= 2.0
        and fit.delay_s.value < 0.095
    )


def _vehicle_text(base: Vehicle, out: IdentifyOutcome, base_path: Optional[Path]) -> str:
    data = base.model_dump(mode="json")
    lines = [
        f"# Identified by `gameflight identify` from {out.record.path} ({out.record.source} log)",
        f"# base vehicle: {base_path if base_path is not None else 'defaults (set mass_kg and the limits!)'}",
    ]
    if out.hover is not None:
        h = out.hover.hover_throttle
        ok = determined(h, 0.0, 1.0)
        if ok:
            data["thrust"]["hover_throttle"] = round(h.value, 4)
        lines.append(
            f"# hover throttle {h.value:.4f}, 95 % CI [{h.low:.4f}, {h.high:.4f}] ({out.hover.fit.n} samples)"
            + ("" if ok else ": not determined, kept from the base")
        )
    else:
        lines.append("# hover throttle: not identified (kept from the base)")
    if out.curve is not None:
        k = out.curve.thr_mdl_fac
        lines.append(
            f"# thrust curve (PX4 THR_MDL_FAC form, signal: {out.curve_signal}): k = {k.value:.3f}, "
            f"95 % CI [{k.low:.3f}, {k.high:.3f}]" + ("" if 0.0 <= k.value <= 1.0 else " (outside [0, 1]: not a curve)")
        )
        lines.append("#   (PX4 applies THR_MDL_FAC on its output side; the thrust gameflight sends stays linear)")
    base_has_loop = "rate_loop" in base.model_fields_set
    tc = list(data["rate_loop"]["time_constant_s"])
    fits = []
    for i, f in enumerate(out.rates):
        kept = "kept from the base" if base_has_loop else "the base has none"
        if f is None:
            lines.append(f"# rate loop {AXES[i]}: not identified ({kept})")
            continue
        ok = rate_fit_determined(f)
        if ok:
            tc[i] = round(f.time_constant_s.value, 5)
            fits.append(f)
        lines.append(
            f"# rate loop {AXES[i]}: T = {f.time_constant_s.value * 1e3:.1f} ms "
            f"[{f.time_constant_s.low * 1e3:.1f}, {f.time_constant_s.high * 1e3:.1f}], "
            f"delay {f.delay_s.value * 1e3:.1f} ms [{f.delay_s.low * 1e3:.1f}, {f.delay_s.high * 1e3:.1f}], "
            f"gain {f.gain.value:.3f}" + ("" if ok else f": not determined ({kept})")
        )
    if base_has_loop:
        data["rate_loop"]["time_constant_s"] = tc
        if fits:  # one delay in the vehicle model: the median over the axes determined
            data["rate_loop"]["delay_s"] = round(float(np.median([f.delay_s.value for f in fits])), 5)
        if len(fits) < 3:
            lines.append(
                f"# rate_loop: {3 - len(fits)} of 3 axes not measured here: those values are the base's "
                f"({base_path if base_path is not None else 'defaults'})"
            )
    elif len(fits) == 3:  # written only when every axis was measured (the base gives none to fall back on)
        data["rate_loop"] = {
            "time_constant_s": tc,
            "delay_s": round(float(np.median([f.delay_s.value for f in fits])), 5),
        }
    else:
        data.pop("rate_loop", None)
        lines.append(
            f"# rate_loop: not written ({len(fits)} of 3 axes determined, and the base vehicle has none: "
            "nothing measured to stand for the rest)"
        )
    text = "\n".join(lines) + "\n" + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)
    return text


def identify(
    log: Path,
    out: Path,
    *,
    base: Optional[Path] = None,
    plot: Optional[Path] = None,
    min_height_m: float = 0.2,
) -> IdentifyOutcome:
    """Read ``log``, fit, write the vehicle file ``out`` (.yaml) and the figure (``plot``, default
    ``<out stem>.fit.png`` beside it). Raises InputError when nothing could be identified or a path is wrong."""
    out = Path(out)
    for what, p in (("log", log), ("--base", base), ("-o", out)):
        _refuse_control_characters(what, p)
    if out.suffix.lower() not in (".yaml", ".yml"):
        raise InputError(f"-o {out}: the vehicle file must end in .yaml")
    plot = Path(plot) if plot is not None else out.with_name(out.stem + ".fit.png")
    if plot.suffix.lower() != ".png":
        raise InputError(f"--plot {plot}: the file must end in .png")
    base_vehicle = load_vehicle(base) if base is not None else Vehicle(name=out.stem, mass_kg=1.0)
    record = read_flight(log)
    result = identify_record(record, min_height_m=min_height_m)
    if result.hover is None and not any(f is not None for f in result.rates):
        raise InputError(f"{log}: nothing to identify ({'; '.join(result.notes)})")
    text = _vehicle_text(base_vehicle, result, base)
    try:
        vehicle = Vehicle(**yaml.safe_load(text))
    except ValueError as exc:  # pydantic's ValidationError is a ValueError
        raise InputError(f"the identified vehicle is not valid ({exc}); nothing written") from None
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_identification(result, plot)
    with create_log(out, replace=True) as fh:
        fh.write(text)
    result.vehicle, result.vehicle_path, result.plot_path = vehicle, out, plot
    load_vehicle(out)  # it loads back
    result.json_path = out.with_name(out.stem + ".fit.json")
    with create_log(result.json_path, replace=True) as fh:
        fh.write(json.dumps(result.as_dict(), indent=2, default=_num) + "\n")
    return result


def _refuse_control_characters(what: str, path: Optional[Path]) -> None:
    """A path goes into the vehicle file's comments: a newline or other control character in it would start a
    line of YAML of its own (a key the file never measured). Refused, before anything is written."""
    if path is None:
        return
    text = str(path)
    bad = sorted({c for c in text if unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp")})
    if bad:
        names = ", ".join(repr(c) for c in bad)
        raise InputError(
            f"{what} {text!r}: the file name contains control characters ({names}); rename the file (nothing written)"
        )


def _num(v):
    if isinstance(v, (np.floating, np.integer)):
        return float(v)
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return str(v)
