"""The layered house of docs/architecture.md, enforced.

The contracts live in pyproject.toml ([tool.importlinter]); import-linter (grimp) reads every import
statement of the package, at module top or inside a function, so a lazy import cannot hide an
upward dependency. A second check forbids lazy imports of gameflight's own modules outside the
CLI's command bodies and the package's lazy public API (gameflight/__init__.py).
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "gameflight"


def _lint(root: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(root))
    script = (
        "import sys; from importlinter.cli import lint_imports; "
        "sys.exit(lint_imports(config_filenames=('pyproject.toml',), no_cache=True))"
    )
    return subprocess.run(
        [sys.executable, "-c", script], cwd=root, env=env, capture_output=True, text=True, timeout=120
    )


def test_import_contracts_hold():
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "BROKEN" not in r.stdout
    assert "KEPT" in r.stdout


LINTED = ("gameflight", "tests", "benchmarks")


def _ruff(*args: str) -> subprocess.CompletedProcess:
    """``python -m ruff ARGS gameflight tests benchmarks`` from the repository root (its pyproject config)."""
    return subprocess.run(
        [sys.executable, "-m", "ruff", *args, "--no-cache", *LINTED],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_ruff_check_is_clean():
    r = _ruff("check")
    assert r.returncode == 0, r.stdout + r.stderr


def test_ruff_format_is_clean():
    r = _ruff("format", "--check")
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize(
    "victim, planted, message",
    [
        (
            "core/quat.py",
            "from gameflight.cli import app  # planted\n",
            "gameflight.core is not allowed to import gameflight.cli",
        ),
        (
            "config/vehicle.py",
            "def _lazy():\n    import gameflight.sim.plant  # planted, lazily\n",
            "gameflight.config is not allowed to import gameflight.sim",
        ),
        ("core/game.py", "import rich  # planted\n", "gameflight.core is not allowed to import rich"),
    ],
)
def test_an_upward_import_breaks_the_contract(tmp_path, victim, planted, message):
    """The checker is not vacuous: a copy of the package with one upward import fails it, naming it."""
    shutil.copytree(PACKAGE, tmp_path / "gameflight", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / "gameflight" / victim
    target.write_text(target.read_text() + "\n" + planted)
    r = _lint(tmp_path)
    assert r.returncode != 0, r.stdout
    assert "BROKEN" in r.stdout
    assert message in " ".join(r.stdout.split()), r.stdout


#: the lazy imports of gameflight's own modules allowed outside the CLI, (file, module) -> why. Each is a module
#: whose import is a heavy third-party package's, kept out of the commands that never use it
#: (tests/test_startup.py checks they stay out).
ALLOWED_LAZY = {
    ("gameflight/sim/batch.py", "gameflight.sim.kernel"): (
        "the compiled engine: importing it imports numba (about 0.3 s of CPU) and defines its jitted functions; "
        "imported by the first flight, so `gameflight plan --no-check` and the Python API's planning never load numba"
    ),
    ("gameflight/sim/batch.py", "gameflight.sim.kernel_cache"): (
        "the compiled engine's once-per-environment compile: it imports the kernel (numba) at its top"
    ),
    ("gameflight/sim/plant.py", "gameflight.sim.compiled"): (
        "the compiled laws (numba) the plant steps with: loaded by the first plant built, so importing the sim "
        "package (the planner's check, `plan --no-check`) loads no numba"
    ),
}


def _targets(node: ast.Import | ast.ImportFrom) -> set[str]:
    """The modules (or module.name) an import statement names: ``from a.b import c`` -> {"a.b.c"}."""
    if isinstance(node, ast.Import):
        return {a.name for a in node.names}
    return {f"{node.module}.{a.name}" for a in node.names}


def _lazy_gameflight_imports(path: Path, root: Path = ROOT) -> list[str]:
    """Function-level imports of gameflight modules in one file (module-top imports are fine), less those of
    :data:`ALLOWED_LAZY`."""
    tree = ast.parse(path.read_text(), filename=str(path))
    top = {id(node) for node in tree.body}
    rel = path.relative_to(root).as_posix()
    found = []
    for node in ast.walk(tree):
        if id(node) in top or not isinstance(node, (ast.Import, ast.ImportFrom)):
            continue
        if not getattr(node, "level", 0) and all((rel, t) in ALLOWED_LAZY for t in _targets(node)):
            continue
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
        if isinstance(node, ast.ImportFrom) and node.level:
            names = ["gameflight (relative)"]
        for name in names:
            if name == "gameflight" or name.startswith("gameflight"):
                found.append(f"{rel}:{node.lineno} imports {name} lazily")
    return found


def _allowed_lazy(path: Path) -> bool:
    rel = path.relative_to(PACKAGE).as_posix()
    return rel.startswith("cli/") or rel == "__init__.py"


def test_no_lazy_imports_of_gameflight_modules_outside_the_cli():
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if not _allowed_lazy(path):
            offenders += _lazy_gameflight_imports(path)
    assert offenders == [], "\n".join(offenders)


def test_the_lazy_import_check_finds_a_planted_one(tmp_path):
    """In a copy of the layout (never the package itself: other tests read it, in parallel too)."""
    planted = tmp_path / "gameflight" / "core" / "_planted_lazy_test.py"
    planted.parent.mkdir(parents=True)
    planted.write_text("import numpy\n\ndef f():\n    from gameflight.core import quat\n    return quat\n")
    found = _lazy_gameflight_imports(planted, root=tmp_path)
    assert found == ["gameflight/core/_planted_lazy_test.py:4 imports gameflight.core lazily"]


def test_an_allowed_lazy_import_is_allowed_only_where_listed(tmp_path):
    """ALLOWED_LAZY names a file and a module: the same lazy import elsewhere, or another module beside it, is found."""
    body = "def f():\n    from gameflight.sim import kernel\n    return kernel\n"
    for rel, expect in [
        ("gameflight/sim/batch.py", []),
        ("gameflight/sim/flight.py", ["gameflight/sim/flight.py:2 imports gameflight.sim lazily"]),
    ]:
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(body)
        assert _lazy_gameflight_imports(path, root=tmp_path) == expect
    both = tmp_path / "gameflight" / "sim" / "batch.py"
    both.write_text("def f():\n    from gameflight.sim import kernel, world\n    return kernel, world\n")
    assert _lazy_gameflight_imports(both, root=tmp_path) == ["gameflight/sim/batch.py:2 imports gameflight.sim lazily"]
