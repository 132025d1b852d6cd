"""``python -m gameflight.cli.reproduce [OUTDIR]``: section V of the paper in SITL (docs/paper-reproduction.md).

Prints the Markdown report of :func:`gameflight.sim.reproduce.reproduce` as it is
computed and writes the figures to OUTDIR (default docs/figures).
"""

from __future__ import annotations

import sys

from gameflight.sim.reproduce import DEFAULT_OUTDIR, reproduce


def main(argv: list[str] | None = None) -> None:
    """Run the reproduction, printing each block of its report as soon as it is known."""
    args = sys.argv[1:2] if argv is None else argv[:1]
    reproduce(args[0] if args else DEFAULT_OUTDIR, on_text=lambda block: print(block, flush=True))


if __name__ == "__main__":
    main()
