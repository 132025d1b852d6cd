"""The Rich consoles of the command line (stdout for results, stderr for errors)."""

from __future__ import annotations


def console(stderr: bool = False, file=None):
    """A Rich console without syntax highlighting and without markup: every value is printed as given.

    Markup is off so that a value from a file (``alpha: "[/bold]"``, a mission name with brackets)
    prints literally instead of raising rich's MarkupError; styles are given as
    :class:`rich.text.Text` spans (:func:`styled`).
    """
    from rich.console import Console

    out = Console(stderr=stderr, file=file, highlight=False, markup=False)
    if stderr and not out.is_terminal:
        out.soft_wrap = True  # an error piped to a log or a test stays one line a message: no wrap inside a path
    return out


def styled(*parts):
    """A :class:`rich.text.Text` of ``parts``: plain strings, or ``(text, style)`` pairs (never parsed as markup)."""
    from rich.text import Text

    return Text.assemble(*parts)


def notice_engine_compile() -> None:
    """Say on stderr, before the first flight in a new environment, that the SITL engine compiles once."""
    from gameflight.sim.kernel import compiled_in_cache

    if not compiled_in_cache():
        console(stderr=True).print(
            "compiling the SITL engine once for this environment (numba; about 35 s on 2 idle cores, "
            "cached afterwards)...",
            style="dim",
        )
