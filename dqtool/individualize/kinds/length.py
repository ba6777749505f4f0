"""``kind: length``: the rest-pose distance between two joint centres; the fit scales the segments between them."""

from __future__ import annotations

import numpy as np

from . import Kind, register


@register
class Length(Kind):
    name = "length"
    solve = "segment"
    tolerance = (0.005, 1.0)
    description = "the rest-pose world distance between the two joint centres"

    def measure(self, geometry, site):
        start, end = (geometry.node_positions[geometry.lookup[j]] for j in (site.start, site.end))
        return float(np.linalg.norm(end - start)) * geometry.mm_per_unit, ""
