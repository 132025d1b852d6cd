"""``gameflight report``: the figures, the metrics per phase and the HTML page of one flight log.

Any log :func:`gameflight.logs.read_flight` reads (a ``fly`` flight folder, a ``sitl --log`` CSV, a PX4 ULog).
The figures are :mod:`gameflight.report.flight_report`'s, the metrics :func:`gameflight.logs.record.phase_metrics`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from gameflight.errors import InputError
from gameflight.link.logfile import create_log
from gameflight.logs import read_flight
from gameflight.logs.record import FlightRecord, PhaseMetrics, phase_metrics
from gameflight.report.flight_report import FIGURES, draw_figure, figure_png, html_page

__all__ = ["ReportOutcome", "build_report", "build_reports", "report_record", "default_outdir"]


@dataclass(eq=False)
class ReportOutcome:
    """What :func:`build_report` wrote: the record read, its metrics, the figure files and the page."""

    record: FlightRecord
    metrics: list  #: PhaseMetrics per phase, then the scored window
    outdir: Path
    figures: dict = field(default_factory=dict)  #: name -> PNG path
    html_path: Optional[Path] = None

    def as_dict(self) -> dict:
        return {
            "log": str(self.record.path),
            "source": self.record.source,
            "metrics": [m.as_dict() for m in self.metrics],
            "figures": {k: str(v) for k, v in self.figures.items()},
            "html": str(self.html_path) if self.html_path is not None else None,
            "notes": list(self.record.notes),
        }


def default_outdir(log: Path) -> Path:
    """``<folder>/report`` for a fly folder, ``<log stem>_report`` beside a file."""
    log = Path(log)
    return log / "report" if log.is_dir() else log.with_name(log.stem + "_report")


def report_record(record: FlightRecord, outdir: Path, *, html: bool = False) -> ReportOutcome:
    """Write the figures of ``record`` (and, with ``html``, ``report.html``) into ``outdir``."""
    outdir = Path(outdir)
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"-o {outdir}: cannot make the folder ({exc.strerror or exc})") from None
    metrics: list[PhaseMetrics] = phase_metrics(record)
    pngs = {name: figure_png(draw_figure(name, record)) for name in FIGURES}
    figures = {}
    for name, png in pngs.items():
        path = outdir / f"{name}.png"
        with create_log(path, binary=True, replace=True) as fh:
            fh.write(png)
        figures[name] = path
    out = ReportOutcome(record, metrics, outdir, figures)
    if html:
        extra = {k: record.meta.get(k) for k in ("mission", "controller", "alpha", "beta", "disturbance", "sys_name")}
        page = html_page(record, metrics, pngs, extra={k: v for k, v in extra.items() if v is not None})
        out.html_path = outdir / "report.html"
        with create_log(out.html_path, replace=True) as fh:
            fh.write(page)
    return out


def build_report(log: Path, outdir: Optional[Path] = None, *, html: bool = False) -> ReportOutcome:
    """Read ``log`` and write its report into ``outdir`` (default :func:`default_outdir`)."""
    record = read_flight(log)
    return report_record(record, Path(outdir) if outdir is not None else default_outdir(Path(log)), html=html)


def build_reports(logs: list, outdir: Optional[Path] = None, *, html: bool = False) -> list[ReportOutcome]:
    """:func:`build_report` of each log; with several and ``outdir``, each into ``outdir/<log name>`` (two logs of
    one name refused). Every log is read before anything is written: a bad one names itself, nothing half-done."""
    logs = [Path(p) for p in logs]
    if not logs:
        raise InputError("no log given")
    if outdir is not None and len(logs) > 1:
        names = [p.name if p.is_dir() else p.stem for p in logs]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"-o {outdir} with several logs named {', '.join(dup)}: each needs its own -o")
        dirs = [Path(outdir) / n for n in names]
    else:
        dirs = [Path(outdir) if outdir is not None else default_outdir(p) for p in logs]
    records = [read_flight(p) for p in logs]
    return [report_record(r, d, html=html) for r, d in zip(records, dirs)]
