"""Figures of the bent-cylinder benchmark scene (method.md section 5): the library's, in ``dqtool.compare.figures``.

``dqtool compare`` measures the same figures on any asset, so they live in the library; this module keeps the names
the benchmarks and the plugins' tests import.
"""

from __future__ import annotations

from dqtool.compare.figures import (  # noqa: F401
    SceneFigures,
    bone_segments,
    distance_to_segments,
    edge_strain,
    is_closed,
    scene_figures,
    signed_volume,
    unique_edges,
    vertex_strain_spread,
)

__all__ = [
    "SceneFigures",
    "bone_segments",
    "distance_to_segments",
    "edge_strain",
    "is_closed",
    "scene_figures",
    "signed_volume",
    "unique_edges",
    "vertex_strain_spread",
]
