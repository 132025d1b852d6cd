"""Tables readable at any width: 80 columns (a pipe, a log, a small terminal) as well as a wide terminal.

Every table of the command line is printed through :func:`emit`:

- the cells and headers wrap at spaces (Rich's ``fold`` overflow), never cut to ``con...``;
- when even one word per column does not fit the console's width (Rich's minimum measure of the table), the
  table is printed stacked instead: one block per row, ``header: value`` a line, so no cell is cut;
- not on a terminal (a pipe, a file, a test), the borders are ASCII and there are no styles: plain text.
"""

from __future__ import annotations

from rich import box
from rich.console import Console
from rich.table import Table
from rich.text import Text

__all__ = ["table", "emit", "stacked_lines"]


def table(title: str | None, columns, console: Console, *, show_header: bool = True, **kw) -> Table:
    """A :class:`rich.table.Table` with ``columns`` (names), left-justified title; borders for ``console``."""
    t = Table(title=title, title_justify="left", show_header=show_header, **kw)
    for col in columns:
        t.add_column(col)
    return t


def _plain(cell) -> str:
    return cell.plain if isinstance(cell, Text) else str(cell)


def stacked_lines(t: Table) -> list[str]:
    """The rows of ``t`` as blocks of ``header: value`` lines (a header-less table: ``first: second``)."""
    cols = t.columns
    n = max((len(c._cells) for c in cols), default=0)
    heads = [_plain(c.header) for c in cols]
    out = []
    if t.title:
        out.append(_plain(t.title))
    for r in range(n):
        cells = [_plain(c._cells[r]) if r < len(c._cells) else "" for c in cols]
        if t.show_header:
            if out and r:
                out.append("")
            out.append(f"- {heads[0]}: {cells[0]}")
            out.extend(f"  {h}: {v}" for h, v in zip(heads[1:], cells[1:]))
        else:  # quantity / value tables
            out.append(f"  {cells[0]}: {' '.join(cells[1:])}".rstrip())
    return out


def emit(console: Console, t: Table) -> None:
    """Print ``t`` readable at ``console.width`` (module docstring)."""
    plain = not console.is_terminal
    if plain:
        t.box = box.ASCII
    for col in t.columns:
        col.overflow = "fold"
        col.no_wrap = False
        words = [w for cell in [col.header, *col._cells] for w in _plain(cell).split()]
        col.min_width = max([col.min_width or 0, *(len(w) for w in words)])  # wrap at spaces, not inside a word
    unbounded = console.options.update_width(10**6)  # Rich clamps a measure to the width: measure unclamped
    if t.__rich_measure__(console, unbounded).minimum > console.width:
        for line in stacked_lines(t):
            console.print(line, markup=False, highlight=False, soft_wrap=False, overflow="fold")
        return
    _fit_widths(console, t)
    console.print(t)


def _fit_widths(console: Console, t: Table) -> None:
    """Fixed column widths that fit ``console.width``: each column at least its longest word, the room left
    shared in proportion to what each column would take more (Rich's own collapse can overshoot by a column)."""
    cols = t.columns
    lo = [c.min_width or 1 for c in cols]
    hi = [max([lo[i], *(len(_plain(x)) for x in [c.header, *c._cells])]) for i, c in enumerate(cols)]
    pad = sum(t.padding[1] + t.padding[3] for _ in cols) if t.padding else 0
    edges = (len(cols) + 1) if t.box is not None and t.show_edge else max(len(cols) - 1, 0)
    room = console.width - pad - edges - sum(lo)
    if sum(hi) - sum(lo) <= room:
        return  # everything fits at its natural width
    extra = [h - m for h, m in zip(hi, lo)]
    share = [int(room * e / sum(extra)) for e in extra]
    for c, m, sh in zip(cols, lo, share):
        c.width = m + sh
