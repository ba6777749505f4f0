"""``dqtool compare``'s figures as a text table or a JSON document."""

from __future__ import annotations

from typing import Any

from .figures import REGION
from .session import Comparison

COLUMNS = (
    ("volume", "volume_ratio", "{:.4f}"),
    ("bulge max", "bulge_max", "{:.4f}"),
    ("bulge mean", "bulge_mean", "{:.4f}"),
    ("collapse min", "collapse", "{:.4f}"),
    ("collapse mean", "collapse_mean", "{:.4f}"),
    ("seam", "seam", "{:.4f}"),
    ("self-int", "self_intersection", "{:.4f}"),
    ("ms/frame", "ms_per_frame", "{:.3g}"),
)
DEFINITIONS = {
    "radial_change": "d - r: posed distance to the nearest posed bone segment minus the rest distance to the nearest "
    "rest bone segment (segments joint -> child, a childless joint as a point), asset units",
    "region": f"vertices within {REGION:g} joint radii of the joint at rest, not on a bone",
    "bulge_max": "max of (d - r) / r over the region, joint radii",
    "bulge_mean": "mean of max((d - r) / r, 0) over the region, joint radii",
    "collapse": "min of (d - r) / r over the region, joint radii (negative: inward)",
    "collapse_mean": "mean of min((d - r) / r, 0) over the region, joint radii",
    "mean_error": "mean of |d - r| / r over the region, joint radii",
    "volume_ratio": "posed / rest signed volume of the merged skinned mesh; null when it is not closed",
    "seam": "largest difference of edge strain (posed / rest length - 1) between two edges of a region vertex",
    "self_intersection": "share of the posed surface's area lying inside the posed mesh (centroid nudged along the "
    "triangle's normal has winding number > 0.5); 0 when the surface does not cross itself, null when not closed",
    "ms_per_frame": "best of 3 deform calls on 8 copies of the frame, method cache warm, divided by 8; null when "
    "not timed",
}


def method_rows(comparison: Comparison) -> list[dict[str, Any]]:
    """One dict per method: its name, every figure, and its time per frame."""
    return [{"method": r.name, **r.figures.as_dict(), "ms_per_frame": r.ms_per_frame} for r in comparison.results]


def as_json(comparison: Comparison, output: str, layout) -> dict[str, Any]:
    """The JSON document ``--format json`` prints."""
    joint = comparison.joint
    return {
        "asset": comparison.source,
        "output": str(output),
        "time": comparison.time,
        "animation": comparison.animation,
        "joint": {
            "name": joint.name,
            "skin": joint.skin,
            "index": joint.index,
            "bend_deg": joint.bend_deg,
            "radius": joint.radius,
            "chosen": "given" if joint.given else "most bent",
        },
        "methods": method_rows(comparison),
        "definitions": DEFINITIONS,
        "picture": {
            "width": layout.width,
            "height": layout.height,
            "panels": [{"method": name, "box": list(box)} for name, box in layout.panels],
            "colour": {"quantity": "radial change d - r", "units": "asset units", "range": list(layout.colour_range)},
        },
    }


def text_table(comparison: Comparison) -> str:
    """A fixed-width table: one row per method."""
    rows = method_rows(comparison)
    cells = [["method"] + [title for title, _, _ in COLUMNS]]
    for row in rows:
        cells.append([row["method"]] + [cell(row[key], fmt) for _, key, fmt in COLUMNS])
    widths = [max(len(line[k]) for line in cells) for k in range(len(cells[0]))]
    lines = [
        "  ".join(text.ljust(w) if k == 0 else text.rjust(w) for k, (text, w) in enumerate(zip(line, widths)))
        for line in cells
    ]
    return "\n".join(lines)


def cell(value, fmt: str) -> str:
    return "n/a" if value is None else fmt.format(value)


def summary(comparison: Comparison, output: str) -> str:
    """The one line said on stderr."""
    joint = comparison.joint
    how = "given" if joint.given else "most bent"
    count = len(comparison.results)
    return (
        f"{output}: {count} method{'' if count == 1 else 's'} at {comparison.time:.6g} s, joint {joint.name!r} ({how}, "
        f"{joint.bend_deg:.1f}° bend, joint radius {joint.radius:.4g}); bulge and collapse in joint radii"
    )
