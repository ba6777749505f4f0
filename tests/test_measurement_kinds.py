"""Measurement kinds as a registry: a new kind is one class (here, in this file) and nothing else changes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dqtool.errors import InputErrors
from dqtool.individualize import kinds
from dqtool.individualize.fit import Request, individualize
from dqtool.individualize.kinds.girth import Girth
from dqtool.individualize.kinds.schema import packaged_profile_schema, profile_schema
from dqtool.individualize.measure import measure
from dqtool.individualize.profiles import load_profile, parse_profile
from dqtool.individualize.report import tolerance_mm
from dqtool.individualize.templates import TEMPLATES

RADIUS_PROFILE = """\
schema: dqtool-profile/1
name: arm-radius
measurements:
  forearm_length:
    kind: length
    left: {from: elbow_l, to: wrist_l}
  forearm_radius:
    kind: radius
    at: 0.25
    left: {from: elbow_l, to: wrist_l}
"""


class Radius(Girth):
    """A toy kind: a girth's tape length over 2 pi (the radius of the circle of the same perimeter)."""

    name = "radius"
    tolerance = (0.02, 0.5)
    description = "a girth over 2 pi"

    def measure(self, geometry, site):
        perimeter, note = super().measure(geometry, site)
        return perimeter / (2 * math.pi), note


@pytest.fixture
def radius_kind():
    kinds.register(Radius)
    yield kinds.kind_of("radius")
    kinds.unregister("radius")


def test_built_in_kinds_are_registered_and_the_packaged_schema_is_generated_from_them():
    assert kinds.kind_names() == ("length", "girth", "height", "extent")
    assert {k.solve for k in kinds.REGISTRY.values()} == set(kinds.SOLVES)
    assert profile_schema() == packaged_profile_schema()


def test_an_unknown_kind_is_refused_with_the_registered_ones():
    text = RADIUS_PROFILE.replace("kind: radius", "kind: radiu")
    with pytest.raises(InputErrors, match="one of length, girth, height, extent"):
        parse_profile(text, "p.yaml")


def test_a_kind_added_in_one_file_is_parsed_measured_fitted_reported_and_in_the_schema(radius_kind):
    profile = parse_profile(RADIUS_PROFILE, "p.yaml")
    assert profile.definitions["forearm_radius"].site("left").at == 0.25
    arm = TEMPLATES["arm"]()
    girth = {m.name: m.value_mm for m in measure(arm, load_profile("arm"))}["forearm_girth"]
    radius = {m.name: m.value_mm for m in measure(arm, profile)}["forearm_radius"]
    assert radius == pytest.approx(girth / (2 * math.pi), rel=1e-9)

    twin, result = individualize(arm, profile, [Request("forearm_radius", "left", 1.1 * radius)])
    remeasured = {m.name: m.value_mm for m in measure(twin, profile)}["forearm_radius"]
    assert abs(remeasured - 1.1 * radius) <= tolerance_mm("radius", 1.1 * radius)
    assert tolerance_mm("radius", 10.0) == 0.5
    assert [g.kind for g in result.goals] == ["radius"]
    assert not np.allclose(twin.meshes[0].primitives[0].positions, arm.meshes[0].primitives[0].positions)

    schema = profile_schema()
    assert "radius" in schema["$defs"]["definition"]["properties"]["kind"]["enum"]
    assert "kind radius: a girth over 2 pi" in schema["description"]


def test_a_kind_registered_twice_under_one_name_is_an_error(radius_kind):
    class Other(Girth):
        name = "radius"

    with pytest.raises(ValueError, match="registered twice"):
        kinds.register(Other)
