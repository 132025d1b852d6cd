"""The spec classes are the registries: unions, error tags, natural durations and docs read off them."""

from __future__ import annotations

import re
from pathlib import Path
from typing import get_args

from gameflight.config import mission as mission_module
from gameflight.config.references import PATH_SPECS, YAW_SPECS, PathSpec, YawSpec, kind_of

DOCS = Path(__file__).resolve().parents[1] / "docs" / "missions.md"


def _doc_kinds(section: str) -> list[str]:
    text = DOCS.read_text(encoding="utf-8")
    body = text.split(section, 1)[1].split("\n\n", 1)[0]
    return re.findall(r"^\| `([a-z_0-9]+)` \|", body, flags=re.M)


def test_unions_and_tags_are_the_spec_classes():
    path_kinds = [kind_of(c) for c in PATH_SPECS]
    yaw_kinds = [kind_of(c) for c in YAW_SPECS]
    assert path_kinds[:7] == ["viviani", "circle", "figure_eight", "hover", "line", "waypoints", "csv"]
    assert yaw_kinds == ["constant", "velocity", "given"]
    assert get_args(get_args(PathSpec)[0]) == PATH_SPECS
    assert get_args(get_args(YawSpec)[0]) == YAW_SPECS
    assert mission_module._UNION_TAGS == set(path_kinds) | set(yaw_kinds)


def test_docs_list_every_kind():
    assert _doc_kinds("### Reference kinds") == [kind_of(c) for c in PATH_SPECS]
    assert _doc_kinds("### Yaw kinds") == [kind_of(c) for c in YAW_SPECS]
