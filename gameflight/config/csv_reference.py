"""The CSV reference reader: a file of timed samples -> a core :class:`~gameflight.core.references.base.Reference`.

File I/O lives here, in config; the fit (a quintic spline of the positions,
a cubic spline of the yaw) is :class:`~gameflight.core.references.sampled.SampledPath`
and :class:`~gameflight.core.references.yaw.GivenYaw` in core.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from gameflight.config.files import BoundedReadError, read_bounded
from gameflight.core.references.base import Reference
from gameflight.core.references.sampled import SampledPath
from gameflight.core.references.yaw import GivenYaw
from gameflight.errors import InputError, Problem

__all__ = ["load_csv_reference", "MAX_CSV_BYTES"]

#: reference CSVs larger than this are refused before reading (about 250,000 rows of 64 characters)
MAX_CSV_BYTES = 16_000_000

#: columns of a reference CSV; exactly one of the two yaw columns
_CSV_REQUIRED = ("t", "x", "y", "z")
_CSV_YAW = ("yaw", "yaw_deg")


def _csv_error(file: str, message: str, line: int | None = None, column: str | None = None) -> InputError:
    return InputError(str(Problem(path=f"column '{column}'" if column else "", message=message, line=line, file=file)))


def load_csv_reference(path) -> Reference:
    """Load a sampled reference from a CSV file with the header ``t,x,y,z,yaw``.

    Columns: ``t`` (s, strictly increasing), ``x, y, z`` (m, world frame z up)
    and ``yaw`` (rad, about world z from world x) or ``yaw_deg`` (degrees)
    instead; in any order, no other columns. Blank lines and lines starting
    with ``#`` are skipped. The position is fitted by :class:`SampledPath` (a
    C^4 quintic spline, at least 6 rows) and the yaw, unwrapped, by
    :class:`GivenYaw` with not-a-knot ends (a sampled yaw may still be turning
    at its ends).

    Raises
    ------
    InputError
        Naming the file, the line and the column: unreadable file (or not a regular file, or
        larger than :data:`MAX_CSV_BYTES`), no header,
        a missing, unknown or repeated column, a row with the wrong number of
        fields, a value that is not a finite number, a time that does not
        increase, or fewer than 6 rows.
    """
    name = str(path)
    try:  # size checked before reading; a FIFO, /dev/zero or a directory is refused (config/files.py)
        text = read_bounded(Path(path), MAX_CSV_BYTES, "reference CSV").decode("utf-8")
    except BoundedReadError as exc:
        raise _csv_error(name, exc.message) from None
    except UnicodeDecodeError as exc:
        raise _csv_error(name, f"cannot read the reference CSV: {exc}") from None
    rows = [
        (lineno, [f.strip() for f in fields])
        for lineno, fields in enumerate(csv.reader(text.splitlines()), start=1)
        if fields and any(f.strip() for f in fields) and not fields[0].lstrip().startswith("#")
    ]
    if not rows:
        raise _csv_error(name, "empty file: expected a header t,x,y,z,yaw")
    head_line, header = rows[0]
    header = [h.lower() for h in header]
    for i, col in enumerate(header):
        if col in header[:i]:
            raise _csv_error(name, "repeated column", head_line, col)
        if col not in _CSV_REQUIRED + _CSV_YAW:
            raise _csv_error(name, "unknown column (expected t, x, y, z and yaw or yaw_deg)", head_line, col)
    for col in _CSV_REQUIRED:
        if col not in header:
            msg = "missing column (the header must name t, x, y, z and yaw or yaw_deg)"
            raise _csv_error(name, msg, head_line, col)
    yaw_cols = [c for c in _CSV_YAW if c in header]
    if len(yaw_cols) != 1:
        msg = "missing column (give yaw in rad or yaw_deg)" if not yaw_cols else "give either yaw or yaw_deg, not both"
        raise _csv_error(name, msg, head_line, "yaw")
    yaw_col = yaw_cols[0]
    data = np.empty((len(rows) - 1, len(header)))
    prev_t, prev_line = -np.inf, None
    t_index = header.index("t")
    for r, (lineno, fields) in enumerate(rows[1:]):
        if len(fields) != len(header):
            raise _csv_error(name, f"expected {len(header)} fields ({','.join(header)}), got {len(fields)}", lineno)
        for c, (col, field) in enumerate(zip(header, fields)):
            try:
                value = float(field)
            except ValueError:
                raise _csv_error(name, f"not a number: {field!r}", lineno, col) from None
            if not np.isfinite(value):
                raise _csv_error(name, f"value is not finite: {field!r}", lineno, col)
            data[r, c] = value
        t_now = data[r, t_index]
        if t_now <= prev_t:
            raise _csv_error(
                name, f"time {t_now:g} s does not increase (previous {prev_t:g} s on line {prev_line})", lineno, "t"
            )
        prev_t, prev_line = t_now, lineno
    if data.shape[0] < 6:
        raise _csv_error(name, f"needs at least 6 data rows for the quintic spline fit, got {data.shape[0]}")
    col = {h: data[:, i] for i, h in enumerate(header)}
    yaw = col[yaw_col] if yaw_col == "yaw" else np.deg2rad(col[yaw_col])
    path_ = SampledPath(times_s=col["t"], positions=np.stack([col["x"], col["y"], col["z"]], axis=-1))
    return Reference(path_, GivenYaw(times_s=col["t"], yaw_rad=yaw, end_rates_zero=False))
