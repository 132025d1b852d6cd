"""The Rich consoles of the command line (stdout for results, stderr for errors)."""

from __future__ import annotations


def console(stderr: bool = False):
    """A Rich console without syntax highlighting (values are printed as given)."""
    from rich.console import Console

    return Console(stderr=stderr, highlight=False)
