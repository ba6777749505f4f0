"""``kind: girth``: a tape round the limb, the perimeter of the convex hull of the rest-pose mesh's cross-section
loops that enclose the bone's point at ``at``, in the plane perpendicular to the bone; the fit solves a radial
factor round the bone there."""

from __future__ import annotations

import numpy as np

from .. import sections
from . import Kind, register


@register
class Girth(Kind):
    name = "girth"
    solve = "radial"
    tolerance = (0.02, 3.0)
    description = (
        "the perimeter of the convex hull of the rest-pose mesh's cross-section loops that enclose the bone's point, "
        "in the plane perpendicular to the bone at `at`"
    )

    def site_options(self, where, spec, problems):
        at = spec.get("at")
        if isinstance(at, bool) or not isinstance(at, (int, float)) or not 0.0 <= float(at) <= 1.0:
            problems.append(f"{where}: a girth needs 'at', a fraction from 0 to 1 along the bone")
            return None
        return {"at": float(at)}

    def site_key_schemas(self):
        return {**super().site_key_schemas(), "at": {"$ref": "#/$defs/fraction"}}

    def measure(self, geometry, site):
        start, end = (geometry.node_positions[geometry.lookup[j]] for j in (site.start, site.end))
        bone = end - start
        if np.linalg.norm(bone) == 0:
            return 0.0, f"joints {site.start} and {site.end} coincide: no bone to measure round"
        perimeter, note = sections.girth(geometry.points, geometry.triangles, start + site.at * bone, bone)
        return perimeter * geometry.mm_per_unit, note
