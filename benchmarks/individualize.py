"""Individualization accuracy: every built-in template and the Mixamo-named fixture fitted to ANSUR II targets.

Run from the repository root::

    python -m benchmarks.individualize            # print the table and replace its section of RESULTS.md
    python -m benchmarks.individualize --no-write # print only

Targets are the ANSUR II percentiles of every standard measurement the rig's profile defines (the 5th-percentile
woman, the median woman and man, the 95th-percentile man), both sides alike.  The clothed Mixamo fixture's thigh
weights are smoothed across the crotch, so its two thigh girths interact and are solved together.  Each fit is re-measured with
``dqtool.individualize.measure`` and its worst residual per kind is compared with the tolerances of the report
(lengths 0.5% or 1 mm, girths 2% or 3 mm, stature 1%).
"""

from __future__ import annotations

import argparse
import sys
import time

from dqtool.individualize.fit import Request, individualize
from dqtool.individualize.measure import measure
from dqtool.individualize.profiles import load_profile
from dqtool.individualize.reference import percentile_targets
from dqtool.individualize.report import tolerance_mm
from dqtool.individualize.templates import TEMPLATES
from fixtures.mixamo import clothed_mixamo_character, mixamo_character

from .results import write_section

COMMAND = "python -m benchmarks.individualize"
SUBJECTS = (("female", "p5"), ("female", "p50"), ("male", "p50"), ("male", "p95"))
KINDS = ("length", "extent", "girth", "height")


def rigs() -> dict[str, tuple]:
    out = {name: (build(), load_profile(name)) for name, build in TEMPLATES.items()}
    out["mixamo fixture"] = (mixamo_character(), load_profile("mixamo"))
    out["clothed mixamo fixture"] = (clothed_mixamo_character(), load_profile("mixamo"))
    return out


def fit_case(asset, profile, sex: str, percentile: str) -> dict:
    targets = percentile_targets(sex, percentile)
    requests = [Request(name, "both", targets[name]) for name in profile.definitions if name in targets]
    start = time.perf_counter()
    twin, result = individualize(asset, profile, requests)
    seconds = time.perf_counter() - start
    remeasured = {(m.name, m.side): m.value_mm for m in measure(twin, profile)}
    worst = {kind: 0.0 for kind in KINDS}
    within = True
    for goal in result.goals:
        residual = remeasured[(goal.name, goal.side)] - goal.target_mm
        worst[goal.kind] = max(worst[goal.kind], abs(residual) / goal.target_mm * 100)
        within &= abs(residual) <= tolerance_mm(goal.kind, goal.target_mm)
    return {
        "worst": worst,
        "within": within,
        "seconds": seconds,
        "rounds": result.rounds,
        "vertices": sum(p.vertex_count for m in asset.meshes for p in m.primitives),
        "goals": len(result.goals),
    }


def table() -> str:
    lines = [
        f"Command: `{COMMAND}`. Targets: ANSUR II percentiles of every standard measurement the profile defines "
        "(both sides alike); the twin re-measured by `dqtool measure`'s definitions. Worst residual per kind, in "
        "% of the target; tolerances: lengths 0.5% or 1 mm, girths 2% or 3 mm, stature 1%.",
        "",
        "| rig | vertices | subject | measurements | length | extent | girth | stature | rounds | fit time | all within |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for name, (asset, profile) in rigs().items():
        for sex, percentile in SUBJECTS:
            case = fit_case(asset, profile, sex, percentile)
            w = case["worst"]
            lines.append(
                f"| {name} | {case['vertices']} | {sex} {percentile} | {case['goals']} | {w['length']:.4f}% | "
                f"{w['extent']:.4f}% | {w['girth']:.4f}% | {w['height']:.4f}% | {case['rounds']} | "
                f"{case['seconds']:.2f} s | {'yes' if case['within'] else 'NO'} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md alone")
    args = parser.parse_args(argv)
    text = table()
    print(text)
    if not args.no_write:
        write_section(f"## Individualization accuracy\n\n{text}\n", "## Individualization accuracy")
    return 0


if __name__ == "__main__":
    sys.exit(main())
