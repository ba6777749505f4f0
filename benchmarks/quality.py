"""Quality benchmark: the bent-cylinder scene of method.md section 5 and the branching scenes of
``fixtures/scenes.py``, for every registered skinning method.

Run from the repository root::

    python -m benchmarks.quality            # print the table, replace the "## Quality" section of RESULTS.md and
                                            # draw docs/images/compare-<scene>.png
    python -m benchmarks.quality --no-write # print only

Each cylinder case poses the fixture ``fixtures.rigs.bent_cylinder`` at its last key with every method from
``dqtool.plugins.skinning_methods()`` (default options) and measures, over the vertices within 2 r of the elbow:
outward bulge (max and mean of the positive part of d - r), collapse (min and mean of the negative part), mean
|d - r| (all in units of r, d the distance to the nearest segment of the bent skeleton), the volume ratio to rest
of the whole closed mesh, and the seam figure (``dqtool.compare.figures``).  Each branching scene is measured the
way ``dqtool compare`` measures any asset: at its last key, around its most bent joint, in each vertex's joint
radius.  It then checks the figures method.md promises for ``dqs-bc``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dqtool import plugins
from dqtool.compare import session
from dqtool.io.files import atomic_output
from dqtool.skinning.pipeline import build_job
from fixtures import scenes
from fixtures.rigs import bent_cylinder

from .results import RESULTS, write_section
from .scene import SceneFigures, scene_figures

IMAGES = Path(__file__).resolve().parents[1] / "docs" / "images"

COMMAND = "python -m benchmarks.quality"
RADIUS = 1.0
ELBOW = 1  # joint index of the bending joint in bent_cylinder

CASES: dict[str, dict] = {
    "45°": {"bend_deg": 45.0},
    "90°": {"bend_deg": 90.0},
    "120°": {"bend_deg": 120.0},
    "90° + 45° twist": {"bend_deg": 90.0, "twist_deg": 45.0},
    "three-bone 90°": {"bend_deg": 90.0, "three_bone": True},
}
COLUMNS = (
    ("bulge max", "bulge_max", "{:.4f}"),
    ("bulge mean", "bulge_mean", "{:.4f}"),
    ("collapse", "collapse", "{:.4f}"),
    ("collapse mean", "collapse_mean", "{:.4f}"),
    ("mean abs(d-r)", "mean_error", "{:.4f}"),
    ("volume", "volume_ratio", "{:.4f}"),
    ("seam", "seam", "{:.4f}"),
)


@dataclass(frozen=True)
class Row:
    case: str
    method: str
    figures: SceneFigures


def pose_case(options: dict, methods: dict) -> dict[str, SceneFigures]:
    """Figures of every method on one bent-cylinder case, posed at the animation's last key."""
    asset = bent_cylinder(radius=RADIUS, **options)
    instance = asset.skinned_instances()[0]
    primitive = asset.meshes[instance.mesh].primitives[0]
    times = np.array([asset.animations[0].end])
    job = build_job(asset, instance, primitive, 0, times)
    rest = np.asarray(primitive.positions, dtype=np.float64)
    joint_positions = job.joint_globals[0, :, :3, 3]
    center = job.rest_globals[ELBOW, :3, 3]
    triangles = primitive.triangles()
    figures = {}
    for name, method in methods.items():
        posed = method.deform(job).positions[0]
        figures[name] = scene_figures(rest, posed, triangles, joint_positions, job.joint_parents, center, RADIUS)
    return figures


def scene_comparison(name: str, methods: dict) -> session.Comparison:
    """One branching scene (``fixtures.scenes.SCENES``) posed at its last key with every method, around its most
    bent joint (untimed: the pictures must not change from run to run)."""
    asset = scenes.SCENES[name]()
    comparison = session.compare(asset, asset.animations[0].end, 0, methods, timing=False)
    comparison.source = f"fixtures.scenes.{name}()"
    return comparison


def scene_case(comparison: session.Comparison, name: str) -> str:
    return f"{name}: {comparison.joint.name} {comparison.joint.bend_deg:.0f}°"


def run(methods: dict | None = None, comparisons: dict | None = None) -> list[Row]:
    """Every case for every method, in case order (cylinder cases, then scenes), methods by name.

    Args:
        comparisons: filled with each scene's :class:`~dqtool.compare.session.Comparison` by scene name.
    """
    methods = plugins.skinning_methods() if methods is None else methods
    methods = dict(sorted(methods.items()))
    rows = []
    for case, options in CASES.items():
        for name, figures in pose_case(options, methods).items():
            rows.append(Row(case, name, figures))
    for name in scenes.SCENES:
        comparison = scene_comparison(name, methods)
        rows.extend(Row(scene_case(comparison, name), r.name, r.figures) for r in comparison.results)
        if comparisons is not None:
            comparisons[name] = comparison
    return rows


def cylinder_comparison(methods: dict) -> session.Comparison:
    """The 90° cylinder as ``dqtool compare`` sees it (the same figures as the "90°" rows)."""
    asset = bent_cylinder(radius=RADIUS, **CASES["90°"])
    comparison = session.compare(asset, asset.animations[0].end, 0, methods, timing=False)
    comparison.source = "fixtures.rigs.bent_cylinder(bend_deg=90)"
    return comparison


def write_pictures(comparisons: dict[str, session.Comparison]) -> list[Path]:
    """``docs/images/compare-<scene>.png`` for every comparison, a panel of the default width per method (needs
    matplotlib)."""
    from dqtool.compare import render

    IMAGES.mkdir(parents=True, exist_ok=True)
    written = []
    for name, comparison in comparisons.items():
        path = IMAGES / f"compare-{name}.png"
        with atomic_output(path) as staged:
            render.render(comparison, staged)
        written.append(path)
    return written


def markdown_table(rows: list[Row]) -> str:
    header = "| case | method | " + " | ".join(title for title, _, _ in COLUMNS) + " |"
    rule = "|---|---|" + "---:|" * len(COLUMNS)
    lines = [header, rule]
    for row in rows:
        values = row.figures.as_dict()
        cells = " | ".join("n/a" if values[key] is None else fmt.format(values[key]) for _, key, fmt in COLUMNS)
        lines.append(f"| {row.case} | {row.method} | {cells} |")
    return "\n".join(lines)


def required_checks(rows: list[Row]) -> list[tuple[str, bool]]:
    """method.md's promises for dqs-bc against dqs at the plain 90° bend, as (statement with figures, holds)."""
    at90 = {row.method: row.figures for row in rows if row.case == "90°"}
    if "dqs" not in at90 or "dqs-bc" not in at90:
        return [("dqs and dqs-bc are both registered", False)]
    dqs, bc = at90["dqs"], at90["dqs-bc"]
    bulge_cut = 1.0 - bc.bulge_max / dqs.bulge_max if dqs.bulge_max > 0 else float("nan")
    error_cut = 1.0 - bc.mean_error / dqs.mean_error if dqs.mean_error > 0 else float("nan")
    return [
        (
            f"max outward bulge cut by >= 80%: {bulge_cut:.1%} ({dqs.bulge_max:.4f} r -> {bc.bulge_max:.4f} r)",
            bulge_cut >= 0.8,
        ),
        (
            f"mean |d-r| cut by >= 30%: {error_cut:.1%} ({dqs.mean_error:.4f} r -> {bc.mean_error:.4f} r)",
            error_cut >= 0.3,
        ),
        (f"volume within 2% of rest: {bc.volume_ratio:.4f}", abs(bc.volume_ratio - 1.0) <= 0.02),
        (f"seam no worse than dqs: {bc.seam:.4f} vs {dqs.seam:.4f}", bc.seam <= dqs.seam + 1e-9),
    ]


def quality_section(rows: list[Row]) -> str:
    checks = "\n".join(f"- {'PASS' if ok else 'FAIL'}: {text}" for text, ok in required_checks(rows))
    return (
        "## Quality\n\n"
        f"Reproduce from the repository root with `{COMMAND}`.\n\n"
        "Bent cylinder (method.md section 5; `fixtures.rigs.bent_cylinder`, r = 1, length 8 r, 80 rings x 32 "
        "segments, sigma = 0.63), posed at the last key; every method with its default options. Figures over the "
        "vertices within 2 r of the elbow (rest pose): bulge max / mean = max and mean of max(d - r, 0), collapse / "
        "collapse mean = min and mean of min(d - r, 0), mean abs(d-r), all in units of r, d = distance to the "
        "nearest segment of the bent skeleton; volume = posed / rest signed volume of the whole closed mesh; seam = "
        "largest difference of edge strain (posed length / rest length - 1) between two edges sharing a vertex.\n\n"
        "Branching scenes (`fixtures/scenes.py`, branch radius 1, their docstrings state what is known of them): "
        "crotch (two legs spread 35° and bent 70° at the hips), knuckles (four sibling fingers bent 90°, 75°, 60°, "
        "45° and spread), shoulder (an arm raised 110° with a 45° twist). Each is posed at its last key and measured "
        "as `dqtool compare` measures any asset, around its most bent joint (named in the case column with its "
        "bend): r is each vertex's rest distance to the nearest rest bone segment (its joint radius), d its posed "
        "distance to the nearest posed segment, the region the vertices within 2 joint radii of the joint (rest "
        "pose). On the cylinder the two ways give the same figures. Pictures: `docs/images/compare-<scene>.png` "
        "(colour: d - r in asset units, one scale per picture).\n\n"
        f"{markdown_table(rows)}\n\n"
        "dqs-bc against dqs at 90° (the figures method.md promises):\n\n"
        f"{checks}\n"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=COMMAND, description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md alone")
    args = parser.parse_args(argv)
    comparisons: dict = {}
    rows = run(comparisons=comparisons)
    section = quality_section(rows)
    print(section)
    if not args.no_write:
        write_section(section, "## Quality")
        print(f"wrote {RESULTS}")
        pictures = {"cylinder": cylinder_comparison(dict(sorted(plugins.skinning_methods().items()))), **comparisons}
        for path in write_pictures(pictures):
            print(f"wrote {path}")
    return 0 if all(ok for _, ok in required_checks(rows)) else 1


if __name__ == "__main__":
    sys.exit(main())
