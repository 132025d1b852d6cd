"""The package version (one place: pyproject.toml says the same; tests/test_cli_edges.py checks --version)."""

__version__ = "0.1.0"
