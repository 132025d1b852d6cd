"""docs/safety.md names a test for every failsafe: each one named must exist, so the table cannot rot."""

from __future__ import annotations

import re

from conftest import ROOT


def test_every_test_named_in_safety_md_exists():
    text = (ROOT / "docs" / "safety.md").read_text()
    refs = set(re.findall(r"(tests/test_\w+\.py)::(\w+)", text))
    assert len(refs) >= 30, refs
    missing = []
    for path, name in sorted(refs):
        source = (ROOT / path).read_text() if (ROOT / path).exists() else ""
        if not re.search(rf"^(async )?def {name}\(", source, flags=re.M):
            missing.append(f"{path}::{name}")
    assert not missing, missing
