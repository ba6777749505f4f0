"""``kind: extent``: the spread along a bone (along its direction on the floor with ``horizontal``) of the
vertices whose top-weighted joint is ``from`` or below it, a foot's heel-to-toe length; the fit scales the bone's
chain by a factor the re-measuring rounds solve for."""

from __future__ import annotations

import numpy as np

from . import Kind, register


@register
class Extent(Kind):
    name = "extent"
    solve = "segment-solved"
    tolerance = (0.005, 1.0)
    description = (
        "the spread, along the bone (on the floor with `horizontal`), of the vertices whose top-weighted joint is "
        "`from` or below it"
    )

    def site_options(self, where, spec, problems):
        horizontal = spec.get("horizontal", False)
        if not isinstance(horizontal, bool):
            problems.append(f"{where}: 'horizontal' is true or false")
            return None
        return {"horizontal": horizontal}

    def site_key_schemas(self):
        return {
            **super().site_key_schemas(),
            "horizontal": {
                "type": "boolean",
                "description": "For an extent: measure along the bone's direction on the floor (a foot's heel-to-toe length).",
            },
        }

    def measure(self, geometry, site):
        start, end = (geometry.node_positions[geometry.lookup[j]] for j in (site.start, site.end))
        bone = end - start
        if site.horizontal:
            bone = bone - (bone @ geometry.up) * geometry.up
        if np.linalg.norm(bone) == 0:
            return 0.0, f"the bone {site.start} - {site.end} has no direction to measure along"
        region = subtree_mask(geometry.parents, geometry.lookup[site.start])[geometry.top_nodes]
        if not region.any():
            return 0.0, f"no vertex follows {site.start} or a joint below it"
        along = geometry.points[region] @ (bone / np.linalg.norm(bone))
        return float(along.max() - along.min()) * geometry.mm_per_unit, ""


def subtree_mask(parents: np.ndarray, node: int) -> np.ndarray:
    """``(Nn,)`` bool: ``node`` and every node below it."""
    inside = np.zeros(len(parents), dtype=bool)
    inside[node] = True
    for _ in range(len(parents)):
        grown = inside | ((parents >= 0) & inside[np.maximum(parents, 0)])
        if np.array_equal(grown, inside):
            break
        inside = grown
    return inside
