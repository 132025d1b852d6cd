"""``gameflight report`` and ``gameflight identify``: the declarations, one call into the library, the renderers."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from gameflight.cli.console import console, styled
from gameflight.cli.tables import emit


def report(
    logs: list[Path] = typer.Argument(
        ...,
        help="Fly flight folders (flight.csv + flight.tlog, or flight.tlog alone), sitl --log CSVs, .tlog or PX4 "
        ".ulg files; each is reported.",
    ),
    outdir: Optional[Path] = typer.Option(
        None,
        "-o",
        "--output",
        help="Folder for the figures (default: FOLDER/report, or LOG_report beside a file); with several logs, "
        "each goes into OUTPUT/NAME.",
    ),
    html: bool = typer.Option(False, "--html", help="Also write one self-contained report.html (figures embedded)."),
    json_out: bool = typer.Option(
        False, "--json", help="Print what was written and the metrics as JSON (a list with several logs)."
    ),
) -> None:
    """Figures of a flight (path, errors with the scored window, rates, thrust, timing, modes) and metrics per phase."""
    from gameflight.services.report import build_reports

    out = console()
    outcomes = build_reports(logs, outdir, html=html)
    if json_out:
        data = [o.as_dict() for o in outcomes]
        out.print_json(json.dumps(data[0] if len(data) == 1 else data, default=_num))
        return
    for log, outcome in zip(logs, outcomes):
        _render_report(out, log, outcome)


def _render_report(out, log: Path, outcome) -> None:
    from gameflight.cli.tables import table
    from gameflight.report.flight_report import flight_summary_rows

    t = table(
        f"{log} ({outcome.record.source})",
        ("phase", "from (s)", "to (s)", "RMS error (m)", "max error (m)", "max yaw (deg)", "saturated (s)"),
        out,
    )
    for m in outcome.metrics:
        t.add_row(
            m.phase,
            *(_fmt(v) for v in (m.t0_s, m.t1_s, m.rms_error_m, m.max_error_m, m.max_yaw_error_deg, m.saturation_s)),
        )
    if outcome.metrics:
        emit(out, t)
    else:
        out.print(f"{log} ({outcome.record.source}): no metrics (the log holds no reference)", markup=False)
    for label, text in flight_summary_rows(outcome.record.meta.get("summary") or {}):
        out.print(f"{label}: {text}", markup=False)
    for note in outcome.record.notes:
        out.print(styled(("note: ", "yellow"), note))
    out.print(f"figures: {outcome.outdir}/ ({', '.join(outcome.figures)})", markup=False)
    if outcome.html_path is not None:
        out.print(f"page: {outcome.html_path}", markup=False)


def identify(
    log: Path = typer.Argument(..., help="A flight log: a sitl --log CSV, a fly flight folder, or a PX4 .ulg."),
    output: Path = typer.Option(..., "-o", "--output", help="The vehicle file to write (.yaml)."),
    vehicle: Optional[Path] = typer.Option(
        None, "--vehicle", help="Vehicle file to start from (name, mass, limits); default: placeholders (mass 1 kg)."
    ),
    plot: Optional[Path] = typer.Option(None, "--plot", help="The fit's figure (default: OUTPUT.fit.png beside it)."),
    json_out: bool = typer.Option(False, "--json", help="Print the fits (values, 95 % intervals) as JSON."),
) -> None:
    """Fit hover throttle, thrust curve (THR_MDL_FAC), rate-loop lag and delay per axis; write a vehicle file."""
    from gameflight.services.identify import AXES
    from gameflight.services.identify import identify as identify_log

    out = console()
    result = identify_log(log, output, base=vehicle, plot=plot)
    if json_out:
        out.print_json(json.dumps(result.as_dict(), default=_num))
        return
    if result.hover is not None:
        h = result.hover.hover_throttle
        out.print(f"hover throttle  {h.value:.4f}  95 % [{h.low:.4f}, {h.high:.4f}]  ({result.hover.fit.n} samples)")
    if result.curve is not None:
        k = result.curve.thr_mdl_fac
        out.print(f"THR_MDL_FAC     {k.value:.3f}   95 % [{k.low:.3f}, {k.high:.3f}]  (signal: {result.curve_signal})")
    for ax, f in zip(AXES, result.rates):
        if f is None:
            out.print(f"rate {ax}: not identified")
            continue
        tc, d = f.time_constant_s, f.delay_s
        out.print(
            f"rate {ax:9s} T {tc.value * 1e3:6.1f} ms [{tc.low * 1e3:.1f}, {tc.high * 1e3:.1f}]  "
            f"delay {d.value * 1e3:5.1f} ms [{d.low * 1e3:.1f}, {d.high * 1e3:.1f}]  gain {f.gain.value:.3f}"
        )
    for note in result.notes:
        out.print(styled(("note: ", "yellow"), note))
    out.print(f"vehicle file: {result.vehicle_path}  figure: {result.plot_path}  fits: {result.json_path}")


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.4g}"


def _num(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return str(v)
