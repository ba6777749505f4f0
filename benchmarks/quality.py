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
of the whole closed mesh, the seam figure and the share of the surface lying inside the mesh
(``dqtool.compare.figures``).  The same runs on hold-out cylinders (``HOLDOUT_CYLINDERS``: other radii, ring and
segment counts and weight widths than the fixture's, which no method was tuned on).  Each branching scene is
measured the way ``dqtool compare`` measures any asset: at its last key, around its most bent joint, in each
vertex's joint radius.  It then names the best method per case (:func:`best_methods`) and checks the figures
method.md promises for ``dqs-bc``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace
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
    ("self-int", "self_intersection", "{:.4f}"),
)
HOLDOUT_CYLINDERS: dict[str, dict] = {
    "r 0.5, 48x24, sigma 0.5": {"radius": 0.5, "length": 4.0, "rings": 48, "segments": 24, "sigma": 0.5},
    "r 2, 96x40, sigma 0.8": {"radius": 2.0, "length": 16.0, "rings": 96, "segments": 40, "sigma": 0.8},
}
"""Cylinders no method was tuned on (other radius, ring and segment counts and weight width), bent like CASES."""
HOLDOUT_BENDS = (45.0, 90.0, 120.0)
BULGE_TARGET = 0.01
"""The bent cylinder's targets: bulge max at most this many r ..."""
VOLUME_TARGET = 0.01
"""... and the volume ratio within this of 1; on the branching scenes the bulge target is half of dqs's."""
SWEEPS: dict[str, tuple[str, tuple[float, ...]]] = {
    "dqs-bc": ("strength", (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5)),
    "dqs-bcx": ("strength", (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5)),
    "bulgefree": ("strength", (0.0, 0.25, 0.5, 0.75, 1.0)),
    "dqs-tube": ("swell", (0.0, 0.005, 0.01, 0.02, 0.04, 0.08)),
}
"""The option each method's trade-off curve varies (the other methods are one point each)."""


@dataclass(frozen=True)
class Row:
    case: str
    method: str
    figures: SceneFigures


def pose_case(options: dict, methods: dict, method_options: dict | None = None) -> dict[str, SceneFigures]:
    """Figures of every method on one bent-cylinder case, posed at the animation's last key.

    Args:
        options: ``bent_cylinder`` arguments (``radius`` defaults to :data:`RADIUS`).
        method_options: options passed to every method's ``deform`` (default: none, the defaults).
    """
    options = {"radius": RADIUS, **options}
    radius = options["radius"]
    asset = bent_cylinder(**options)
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
        posed = method.deform(replace(job, cache={}), **(method_options or {})).positions[0]
        figures[name] = scene_figures(rest, posed, triangles, joint_positions, job.joint_parents, center, radius)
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
    for case, options in holdout_cases().items():
        for name, figures in pose_case(options, methods).items():
            rows.append(Row(case, name, figures))
    for name in scenes.SCENES:
        comparison = scene_comparison(name, methods)
        rows.extend(Row(scene_case(comparison, name), r.name, r.figures) for r in comparison.results)
        if comparisons is not None:
            comparisons[name] = comparison
    return rows


def holdout_cases() -> dict[str, dict]:
    """``bent_cylinder`` arguments of every hold-out case by case name (``HOLDOUT_CYLINDERS`` x ``HOLDOUT_BENDS``)."""
    return {
        f"hold-out {label}: {bend:.0f}°": {**options, "bend_deg": bend}
        for label, options in HOLDOUT_CYLINDERS.items()
        for bend in HOLDOUT_BENDS
    }


def is_cylinder(case: str) -> bool:
    """Cylinder cases (the fixture's and the hold-outs) have absolute targets; the scenes' are relative to dqs."""
    return case in CASES or case.startswith("hold-out")


def targets(case: str, figures: SceneFigures, dqs: SceneFigures) -> dict[str, bool]:
    """Which targets a method's figures meet on one case, against dqs's figures on the same case.

    bulge: <= :data:`BULGE_TARGET` r on a cylinder, <= half of dqs's on a scene; volume: within
    :data:`VOLUME_TARGET` of 1; seam: no worse than dqs's; self-intersection: none where dqs has none, no more than
    dqs's elsewhere.
    """
    bulge_limit = BULGE_TARGET if is_cylinder(case) else dqs.bulge_max / 2
    crossing, dqs_crossing = figures.self_intersection, dqs.self_intersection
    return {
        "bulge": figures.bulge_max <= bulge_limit,
        "volume": figures.volume_ratio is not None and abs(figures.volume_ratio - 1.0) <= VOLUME_TARGET,
        "seam": figures.seam <= dqs.seam + 1e-9,
        "self-int": crossing is not None and dqs_crossing is not None and crossing <= dqs_crossing,
    }


CANDIDATES = ("lbs", "dqs", "dqs-bc", "dqs-bcx", "dqs-tube", "bulgefree", "cor")
"""The methods a case's best is chosen from (the example plugin's ``rigid`` is a test double)."""


def best_methods(rows: list[Row]) -> list[tuple[str, str, dict[str, bool]]]:
    """Per case (in row order): (case, the best method, the targets it meets).  The best meets the bulge target
    if any candidate does, then the most of the others (:func:`targets`); ties go to the smaller mean abs(d-r)
    (dqs meets its own seam and self-intersection figures by definition, so the bulge comes first)."""
    cases = list(dict.fromkeys(row.case for row in rows))
    out = []
    for case in cases:
        figures = {row.method: row.figures for row in rows if row.case == case}
        if "dqs" not in figures:
            continue
        scored = [
            (met["bulge"], sum(met.values()), -f.mean_error, name, met)
            for name, f in figures.items()
            if name in CANDIDATES
            for met in [targets(case, f, figures["dqs"])]
        ]
        *_, name, met = max(scored)
        out.append((case, name, met))
    return out


def best_table(rows: list[Row]) -> str:
    lines = ["| case | best method | targets met | bulge max | volume | seam | self-int | mean abs(d-r) |"]
    lines.append("|---|---|---|---:|---:|---:|---:|---:|")
    figures = {(row.case, row.method): row.figures for row in rows}
    for case, name, met in best_methods(rows):
        f = figures[case, name]
        shown = ", ".join(f"{key} {'yes' if ok else 'no'}" for key, ok in met.items())
        volume = "n/a" if f.volume_ratio is None else f"{f.volume_ratio:.4f}"
        crossing = "n/a" if f.self_intersection is None else f"{f.self_intersection:.4f}"
        lines.append(
            f"| {case} | {name} | {shown} | {f.bulge_max:.4f} | {volume} | {f.seam:.4f} | {crossing} | "
            f"{f.mean_error:.4f} |"
        )
    return "\n".join(lines)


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
        "(colour: d - r in asset units, one scale per picture). self-int = share of the posed surface's area lying "
        "inside the posed mesh (`dqtool.compare.crossing`: winding number of each triangle's centroid nudged along "
        "its normal above 0.5; 0 for a surface that does not cross itself).\n\n"
        "Hold-out cylinders (no method was tuned on them): "
        + "; ".join(
            f"{label}: radius {o['radius']:g}, length {o['length']:g}, {o['rings']} rings x {o['segments']} "
            f"segments, sigma {o['sigma']:g}"
            for label, o in HOLDOUT_CYLINDERS.items()
        )
        + ", bent 45°, 90° and 120°; lengths in their own radius.\n\n"
        f"{markdown_table(rows)}\n\n"
        "Best method per case: the one meeting the bulge target (if any does), then the most of the other targets, "
        "ties to the smaller mean abs(d-r). Targets: bulge "
        f"max <= {BULGE_TARGET} r on a cylinder, <= half of dqs's on a scene; volume within {VOLUME_TARGET:.0%} of "
        "rest; seam no worse than dqs's; self-intersection no more than dqs's (none where dqs has none). "
        f"Candidates: {', '.join(CANDIDATES)}.\n\n"
        f"{best_table(rows)}\n\n"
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
