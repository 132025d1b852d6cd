"""``python -m gameflight.cli``: the same as the ``gameflight`` command."""

from gameflight.cli.app import main

main()
