"""Only gameflight.cli prints: no other module imports rich, typer or click, calls print, or
writes to sys.stdout / sys.stderr (an AST scan of gameflight/, lazy imports included).

Library code reports through return values and callbacks (``on_progress``, ``on_text``,
``on_event``); the command line draws. The scan is a test, so adding a print or a Rich table
to a library module fails CI.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "gameflight"

#: the only package allowed to print
OUTPUT_PACKAGE = "cli"
#: packages only the output layer may import
OUTPUT_LIBRARIES = ("rich", "typer", "click")


def _imports_output_library(name: str | None) -> bool:
    return name is not None and any(name == lib or name.startswith(lib + ".") for lib in OUTPUT_LIBRARIES)


def printing_in(source: str, filename: str = "<module>") -> list[str]:
    """Every place in ``source`` that prints or imports an output library, as ``line: what``."""
    found = []
    for node in ast.walk(ast.parse(source, filename=filename)):
        what = None
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names if _imports_output_library(a.name)]
            what = f"import {', '.join(names)}" if names else None
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and _imports_output_library(node.module):
            what = f"from {node.module} import ..."
        elif isinstance(node, ast.Name) and node.id == "print":
            what = "print"  # a call, or print handed on as a callback
        elif (
            isinstance(node, ast.Attribute)
            and node.attr in ("stdout", "stderr", "__stdout__", "__stderr__")
            and (isinstance(node.value, ast.Name) and node.value.id == "sys")
        ):
            what = f"sys.{node.attr}"
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "print":
            what = ".print(...)"  # a Rich console handed in
        if what is not None:
            found.append(f"{node.lineno}: {what}")
    return sorted(set(found), key=lambda s: (int(s.split(":")[0]), s))


def scan(package: Path) -> dict[str, list[str]]:
    """``{module path relative to package: [line: what, ...]}`` for every module outside the output package."""
    out = {}
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package).as_posix()
        if rel.split("/")[0] == OUTPUT_PACKAGE:
            continue
        hits = printing_in(path.read_text(encoding="utf-8"), filename=str(path))
        if hits:
            out[rel] = hits
    return out


def test_no_library_module_prints_or_imports_rich():
    found = scan(PACKAGE)
    assert not found, "only gameflight/cli may print; return a result or take a callback instead:\n" + "\n".join(
        f"  gameflight/{rel}: {'; '.join(hits)}" for rel, hits in found.items()
    )


def test_the_scan_finds_each_kind_of_printing(tmp_path):
    pkg = tmp_path / "gameflight"
    (pkg / "cli").mkdir(parents=True)
    (pkg / "sim").mkdir()
    (pkg / "cli" / "render.py").write_text("from rich.table import Table\nprint('the CLI may')\n")
    (pkg / "sim" / "quiet.py").write_text("def f(on_text):\n    on_text('fine')\n")
    (pkg / "sim" / "loud.py").write_text(
        "import sys\n"
        "def f(console):\n"
        "    from rich.table import Table\n"  # lazy imports are scanned too
        "    import rich.progress, json\n"
        "    print('x')\n"
        "    console.print(Table())\n"
        "    sys.stdout.write('y')\n"
        "    run(on_text=print)\n"
        "import typer\n"
    )
    assert scan(pkg) == {
        "sim/loud.py": [
            "3: from rich.table import ...",
            "4: import rich.progress",
            "5: print",
            "6: .print(...)",
            "7: sys.stdout",
            "8: print",
            "9: import typer",
        ]
    }
