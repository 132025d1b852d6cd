"""The ``gameflight`` command line: one module per command, each a declaration and one call
into the library; errors become messages and exit codes once, in :func:`gameflight.cli.app.main`."""

from gameflight.cli.app import app, main

__all__ = ["app", "main"]
