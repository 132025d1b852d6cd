"""``gameflight missions``: the missions and vehicles that ship with the package (name, description, file).

Any of them can be named instead of a path: ``gameflight sitl viviani``, ``vehicle: quad_690g``
(:mod:`gameflight.config.shipped`).
"""

from __future__ import annotations

import typer

from gameflight.cli.console import console
from gameflight.cli.tables import emit


def missions(
    json_out: bool = typer.Option(False, "--json", help="Print the lists as JSON on stdout instead of tables."),
) -> None:
    """List the shipped missions, vehicles and campaigns; name one instead of a file (`gameflight sitl viviani`)."""
    import json

    from rich.table import Table

    from gameflight.config.shipped import shipped_campaigns, shipped_missions, shipped_root, shipped_vehicles
    from gameflight.errors import InputError

    root = shipped_root()
    if root is None:
        raise InputError("no shipped missions: this installation of gameflight has no package data")
    found = {"missions": shipped_missions(), "vehicles": shipped_vehicles(), "campaigns": shipped_campaigns()}
    out = console()
    if json_out:
        data = {
            k: [{"name": f.name, "description": f.description, "file": str(f.path)} for f in v]
            for k, v in found.items()
        }
        print(json.dumps(data, indent=2), file=out.file)
        return
    for kind, files in found.items():
        table = Table(title=f"shipped {kind} (files under {root})", title_justify="left")
        table.add_column("name", style="bold", no_wrap=True)
        table.add_column("description")
        table.add_column("file", no_wrap=True)
        for f in files:
            table.add_row(f.name, f.description, str(f.path.relative_to(root)))
        emit(out, table)
    out.print("Name one instead of a file: gameflight sitl viviani; in a mission, vehicle: quad_690g.")
