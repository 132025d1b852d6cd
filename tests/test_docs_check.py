"""benchmarks/docs_check.py over the cheap figures the docs quote (issue 21): each re-run, each found in its
document exactly as the command's value formats. viviani_drag is left to the script (see the report of issue 21:
it prints 0.03636147860645122 where the docs pin 0.036361478606450996, on this branch and at its base 1e8e2b2
alike: a drift older than this test, for the lead to settle)."""

from __future__ import annotations

import sys

import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))
import docs_check  # noqa: E402

pytestmark = pytest.mark.slow


def test_the_cheap_figures_the_docs_quote_are_what_the_commands_print(monkeypatch):
    figures = tuple(f for f in docs_check.FIGURES if f.cheap and "viviani_drag" not in f.command)
    monkeypatch.setattr(docs_check, "FIGURES", figures)
    rows = docs_check.check(cheap_only=True)
    assert len(rows) == len(figures) >= 5
    bad = [r for r in rows if not r["ok"]]
    assert not bad, bad


def test_a_figure_the_docs_do_not_hold_is_reported(monkeypatch):
    wrong = docs_check.Figure("docs/planning.md", ("sitl", "viviani_px4"), lambda d: d["max_error_m"] + 1.0, repr)
    monkeypatch.setattr(docs_check, "FIGURES", (wrong,))
    (row,) = docs_check.check(cheap_only=True)
    assert row["ok"] is False and row["text"] == repr(0.011642054443305568 + 1.0)
