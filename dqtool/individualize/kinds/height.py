"""``kind: height``: the rest-pose mesh's extent along the world up axis (a stature); the fit solves the global
factor of every unmeasured segment for it."""

from __future__ import annotations

from . import Kind, register


@register
class Height(Kind):
    name = "height"
    solve = "global"
    tolerance = (0.01, 0.0)
    sided = False
    description = "the rest-pose mesh's extent along the world up axis"

    def measure(self, geometry, site):
        heights = geometry.points @ geometry.up
        return float(heights.max() - heights.min()) * geometry.mm_per_unit, ""

    def site_key_schemas(self):
        return {}

    def schema_rules(self):
        return [{"not": {"anyOf": [{"required": [key]} for key in ("from", "to", "at", "left", "right")]}}]
