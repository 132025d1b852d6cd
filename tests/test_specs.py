"""The spec classes are the registries: unions, error tags, natural durations and docs read off them."""

from __future__ import annotations

import re
from pathlib import Path
from typing import get_args

from gameflight.config import mission as mission_module
from gameflight.config.fly import PoseSpec
from gameflight.config.references import PATH_SPECS, YAW_SPECS, DerivedPathSpec, PathSpec, YawSpec, kind_of
from gameflight.core.parameters import parameters
from gameflight.core.references.base import PATH_KINDS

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
    pose_kinds = {kind_of(c) for c in get_args(get_args(PoseSpec)[0])}
    assert pose_kinds == {"mavlink", "udp", "mocap"}
    assert mission_module._UNION_TAGS == set(path_kinds) | set(yaw_kinds) | pose_kinds


def test_every_core_kind_has_a_spec_derived_from_it():
    """A core path class with a ``kind`` is a mission kind without a line of config (or keeps its hand-written spec)."""
    derived = {kind_of(c): c for c in PATH_SPECS if issubclass(c, DerivedPathSpec)}
    hand_written = [kind_of(c) for c in PATH_SPECS if not issubclass(c, DerivedPathSpec)]
    assert set(derived) | set(hand_written) >= set(PATH_KINDS)
    assert list(derived) == sorted(derived)  # after the hand-written ones, by kind
    for kind, spec in derived.items():
        assert spec.core_class is PATH_KINDS[kind]
        assert list(spec.model_fields)[1:] == [p.name for p in parameters(spec.core_class)]


def test_docs_list_every_hand_written_kind_and_the_core_kinds_document_themselves():
    """docs/missions.md lists the hand-written kinds in order (and may list derived ones after them); a derived
    kind is documented by its core class: a docstring with its equation, a unit on every parameter."""
    hand_written = [kind_of(c) for c in PATH_SPECS if not issubclass(c, DerivedPathSpec)]
    documented = _doc_kinds("### Reference kinds")
    assert documented[: len(hand_written)] == hand_written
    assert set(documented) <= {kind_of(c) for c in PATH_SPECS}
    for spec in PATH_SPECS:
        if issubclass(spec, DerivedPathSpec):
            assert spec.core_class.__doc__ and "*(t)" in spec.core_class.__doc__, spec
            assert all(p.unit for p in parameters(spec.core_class)), spec
    assert _doc_kinds("### Yaw kinds") == [kind_of(c) for c in YAW_SPECS]


def test_controller_specs_build_their_controllers():
    import numpy as np
    import pytest

    from gameflight.config.controller import controller_spec
    from gameflight.core.baselines import CascadeController, GeometricController
    from gameflight.core.controller import GameController
    from gameflight.core.references import Reference
    from gameflight.core.references.hover import Hover
    from gameflight.errors import InputError
    from gameflight.planner import plan_reference

    schedule, _ = plan_reference(Reference(Hover((0.0, 0.0, 1.0), 2.0)), alpha=0.1, beta=float("inf"), rate_hz=50.0)
    for name, cls in (("game", GameController), ("geometric", GeometricController), ("cascade", CascadeController)):
        controller = controller_spec(name).build(schedule)
        assert type(controller) is cls
        cmd = controller.command(0.0, np.array([0.0, 0.0, 1.0]), np.zeros(3), np.array([1.0, 0, 0, 0]))
        assert abs(cmd.tau - 9.80665) < 1e-6  # at the hover point, every controller commands hover
    with pytest.raises(InputError, match="unknown controller 'pid'; choose game, geometric or cascade"):
        controller_spec("pid")


def test_the_one_rhs_matches_the_terms_vectorised_forms():
    """Dynamics.rhs (floats) against eq. (1) with the terms' numpy forms, at random states."""
    import numpy as np

    from gameflight.config.disturbance import DisturbanceConfig, DragConfig, GustConfig, RateBiasConfig, WindConfig
    from gameflight.core.dynamics import Dynamics
    from gameflight.core.quat import quat_normalize, xi_matrix, z_body

    rng = np.random.default_rng(3)
    dist = DisturbanceConfig(
        drag=DragConfig(d_per_s=(0.3, 0.2, 0.1)),
        body_rate_bias=RateBiasConfig(rad_s=(0.02, -0.01, 0.03)),
        thrust_bias_m_s2=-0.4,
        wind=WindConfig(velocity_m_s=(1.0, -0.5, 0.2), gusts=GustConfig(modes=3)),
    ).build(rng=rng)
    dyn = Dynamics(9.81, dist)
    for _ in range(20):
        t, v, q = rng.uniform(0, 10), rng.normal(size=3), quat_normalize(rng.normal(size=4))
        tau, w = rng.uniform(5, 15), rng.normal(size=3)
        out = dyn.rhs(t, *v, *q, tau, *w)
        a = (tau + dist.thrust_bias_m_s2) * z_body(q) - [0, 0, 9.81] + dist.acceleration(t, v, q)
        qd = 0.5 * xi_matrix(q) @ (w + np.asarray(dist.rate_bias_rad_s))
        np.testing.assert_allclose(out, np.concatenate([a, qd]), atol=1e-12)


def test_every_core_term_has_a_section_key_derived_from_it():
    """A core term with a ``key`` is a key of ``sitl.disturbance`` without a line of config (or keeps its own spec)."""
    from gameflight.config.disturbance import TERM_SPECS, DerivedTermSpec, DisturbanceConfig
    from gameflight.core.dynamics import TERM_KINDS

    keys = [spec.key for spec in TERM_SPECS]
    hand_written = [spec.key for spec in TERM_SPECS if not issubclass(spec, DerivedTermSpec)]
    derived = [spec for spec in TERM_SPECS if issubclass(spec, DerivedTermSpec)]
    assert hand_written == ["drag", "body_rate_bias", "thrust_bias_m_s2", "wind", "force"]
    assert keys == hand_written + sorted(spec.key for spec in derived)
    assert set(keys) >= set(TERM_KINDS)
    assert list(DisturbanceConfig.model_fields) == keys
    for spec in derived:
        assert spec.core_class is TERM_KINDS[spec.key]
        assert list(spec.model_fields) == [p.name for p in parameters(spec.core_class)]
        assert all(p.unit for p in parameters(spec.core_class)), spec
