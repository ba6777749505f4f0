"""Weights on their own (DQ004, DQ007, DQ008, DQ009, DQ014): sums, signs, joint indices, influence counts."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from .core import Finding, Rule, Severity, ValidationContext

# DQ004: a vertex's weights may miss 1 by this much (float and 8/16-bit normalised storage stay well inside it).
WEIGHT_SUM_TOLERANCE = 1e-3
# DQ004: below this total a vertex has no weight at all.
NO_WEIGHT = 1e-6
# DQ009: the compensation reads the three largest weights of a vertex.
COMPENSATED_INFLUENCES = 3
# DQ014: a mesh counts as rigidly bound when at least this share of its vertices has a single influence.
RIGID_SHARE = 0.9


def check_weight_sum(context: ValidationContext) -> Iterator[Finding]:
    """DQ004: each vertex's weights sum to 1 (a vertex with no weight at all is an error)."""
    for item in context.weighted_primitives:
        _, weights = item.weights()
        total = weights.sum(axis=1)
        empty = np.abs(total) <= NO_WEIGHT
        off = (np.abs(total - 1.0) > WEIGHT_SUM_TOLERANCE) & ~empty
        label = context.primitive_label(item)
        if empty.any():
            first = int(np.argmax(empty))
            yield Finding(
                f"{label}: {int(empty.sum())} of {len(total)} vertices have no weight (first: vertex {first}); "
                f"linear skinning collapses them to the origin (DQS leaves them at rest)",
                severity=Severity.ERROR,
                vertex=first,
                data={"count": int(empty.sum())},
                **item.location(),
            )
        if off.any():
            worst = int(np.argmax(np.where(off, np.abs(total - 1.0), -1.0)))
            yield Finding(
                f"{label}: {int(off.sum())} of {len(total)} vertices have weights not summing to 1 "
                f"(worst: vertex {worst}, sum {total[worst]:.4f})",
                vertex=worst,
                data={"count": int(off.sum()), "worst_sum": float(total[worst])},
                **item.location(),
            )


WEIGHT_SUM = Rule(
    "DQ004",
    "weight-sum",
    Severity.WARNING,
    "a vertex's weights do not sum to 1",
    "renormalise the weights in the DCC tool (Blender: Weights > Normalize All) and re-export; dqtool does not "
    "change weights",
    check_weight_sum,
    help=(
        "Linear skinning scales a vertex by its weight sum (a sum of 0.9 pulls it 10% toward the origin); DQS "
        "normalises the blend and hides the error. Float and 8/16-bit normalised storage stay within the "
        "0.001 tolerance; a vertex with no weight at all is an error (linear skinning collapses it to the "
        "origin)."
    ),
    example=(
        "`mesh 0 'Body' primitive 0: 120 of 5000 vertices have weights not summing to 1 (worst: vertex 17, "
        "sum 0.9412)`."
    ),
    autofix=(
        "vertices whose sum is off 1 by more than 0.001 and at most 0.01 (the rounding of 8-bit weights, and "
        "a little more) are renormalised. On a rigid skin DQS and dqs-bc do not move; linear skinning moves "
        "such a vertex by its sum's error times its distance from the origin (and DQS too where a joint "
        "carries a scale), which `--fix` measures and reports. Vertices further off, and vertices without "
        "weight, are left for the DCC tool."
    ),
)


def check_negative_weights(context: ValidationContext) -> Iterator[Finding]:
    """DQ007: no weight is negative."""
    for item in context.weighted_primitives:
        _, weights = item.weights()
        negative = (weights < 0).any(axis=1)
        if negative.any():
            first = int(np.argmax(negative))
            yield Finding(
                f"{context.primitive_label(item)}: {int(negative.sum())} vertices have negative weights "
                f"(first: vertex {first}, weight {weights[first].min():.4g})",
                vertex=first,
                data={"count": int(negative.sum()), "min_weight": float(weights.min())},
                **item.location(),
            )


NEGATIVE_WEIGHT = Rule(
    "DQ007",
    "negative-weight",
    Severity.ERROR,
    "a weight is negative",
    "clean the weights in the DCC tool (Blender: Weights > Clean) and re-export",
    check_negative_weights,
    help=(
        "A negative weight pushes a vertex away from its joint; DQS blends with it into a flipped quaternion "
        "and the compensation's top-3 ranking breaks."
    ),
    example=("`mesh 0 primitive 0: 3 vertices have negative weights (first: vertex 41, weight -0.02)`."),
)


def check_joint_range(context: ValidationContext) -> Iterator[Finding]:
    """DQ008: every JOINTS_n index names a joint of the skin (an index out of range with zero weight: warning)."""
    for item in context.skinned_primitives:
        joints, weights = item.weights()
        count = len(context.asset.skins[item.skin].joints)
        outside = (joints < 0) | (joints >= count)
        weighted = outside & (weights != 0)
        if not outside.any():
            continue
        rows = weighted.any(axis=1) if weighted.any() else outside.any(axis=1)
        first = int(np.argmax(rows))
        slot = int(np.argmax(weighted[first] if weighted.any() else outside[first]))
        if weighted.any():
            message = (
                f"{int(rows.sum())} vertices put weight on joints outside skin {item.skin}'s {count} joints "
                f"(first: vertex {first}, joint index {joints[first, slot]}, weight {weights[first, slot]:.4g})"
            )
            severity = Severity.ERROR
        else:
            message = (
                f"{int(rows.sum())} vertices carry joint indices outside skin {item.skin}'s {count} joints "
                f"with zero weight (first: vertex {first}, index {joints[first, slot]})"
            )
            severity = Severity.WARNING
        yield Finding(
            f"{context.primitive_label(item)}: {message}",
            severity=severity,
            vertex=first,
            data={"count": int(rows.sum()), "joints": count},
            **item.location(),
        )


JOINT_INDEX_RANGE = Rule(
    "DQ008",
    "joint-index-range",
    Severity.ERROR,
    "a JOINTS_n index is outside the skin's joints",
    "re-export the skin so that every JOINTS_n index is a joint of the skin",
    check_joint_range,
    help=(
        "A `JOINTS_n` index beyond the skin's joint list names nothing: runtimes read garbage or crash. An "
        "out-of-range index whose weight is zero is harmless to skinning but rejected by strict loaders (a "
        "warning)."
    ),
    example=(
        "`mesh 0 primitive 0: 8 vertices put weight on joints outside skin 0's 24 joints (first: vertex 3, "
        "joint index 31, weight 0.5)`."
    ),
    autofix=(
        "zero-weight influences that name no joint of the skin (the warning) name joint 0; every pose is "
        "kept. Weighted out-of-range indices are left for the DCC tool."
    ),
)


def influences_beyond(weights: np.ndarray, limit: int) -> tuple[np.ndarray, np.ndarray]:
    """``(used (N,) int64, left_out (N,) float64)``: each vertex's weighted influences and the weight beyond its
    ``limit`` largest, for ``weights (N, K)``."""
    used = (weights > 0).sum(axis=1)
    ranked = -np.sort(-weights, axis=1)
    return used, ranked[:, limit:].sum(axis=1)


def check_influence_count(context: ValidationContext) -> Iterator[Finding]:
    """DQ009: how many vertices have more influences than the compensation reads (the top 3)."""
    for item in context.weighted_primitives:
        _, weights = item.weights()
        used, ignored = influences_beyond(weights, COMPENSATED_INFLUENCES)
        many = used > COMPENSATED_INFLUENCES
        if not many.any():
            continue
        first = int(np.argmax(ignored))
        yield Finding(
            f"{context.primitive_label(item)}: {int(many.sum())} of {len(used)} vertices ({many.mean():.0%}) have "
            f"more than {COMPENSATED_INFLUENCES} influences (up to {int(used.max())}); the compensation reads the top "
            f"{COMPENSATED_INFLUENCES} only (largest weight left out: {ignored[first]:.3f} at vertex {first})",
            vertex=first,
            data={
                "count": int(many.sum()),
                "share": float(many.mean()),
                "max_influences": int(used.max()),
                "max_ignored_weight": float(ignored[first]),
            },
            **item.location(),
        )


INFLUENCE_COUNT = Rule(
    "DQ009",
    "influence-count",
    Severity.INFO,
    f"vertices have more influences than the compensation reads (the top {COMPENSATED_INFLUENCES})",
    f"limit influences to {COMPENSATED_INFLUENCES} in the DCC tool (Blender: Weights > Limit Total) where the "
    "compensation matters",
    check_influence_count,
    help=(
        "The compensation reads the three largest weights of each vertex; weight beyond them moves the vertex "
        "linearly but is not compensated."
    ),
    example=(
        "`mesh 0 primitive 0: 310 of 2000 vertices (16%) have more than 3 influences (up to 6); the "
        "compensation reads the top 3 only ...`."
    ),
    autofix=(
        "trailing sets of `JOINTS_n`/`WEIGHTS_n` that hold only zero weights are removed (the weighted "
        "influences move forward, in their order); every pose is kept. With `--max-influences N` each vertex "
        "keeps its N largest weights (ties: the earlier slot), renormalised: that changes poses, and `--fix` "
        "reports the largest change per method (lbs, dqs, dqs-bc; rest and every key time)."
    ),
)


def check_rigid_binding(context: ValidationContext) -> Iterator[Finding]:
    """DQ014: a mesh whose vertices nearly all follow one joint, where the compensation has nothing to do."""
    for item in context.weighted_primitives:
        _, weights = item.weights()
        single = (weights > 0).sum(axis=1) <= 1
        if single.mean() >= RIGID_SHARE:
            yield Finding(
                f"{context.primitive_label(item)}: {single.mean():.0%} of its {len(single)} vertices follow a single "
                f"joint; DQS and its compensation equal linear skinning there",
                data={"share": float(single.mean())},
                **item.location(),
            )


RIGID_BINDING = Rule(
    "DQ014",
    "rigid-binding",
    Severity.INFO,
    "nearly every vertex follows a single joint",
    "nothing to repair for skinning; blend the weights over the joints in the DCC tool if the mesh should "
    "bend smoothly",
    check_rigid_binding,
    help=(
        "Where a vertex follows one joint, DQS, dqs-bc and linear skinning agree: the compensation has "
        "nothing to do (props, armour plates, robots)."
    ),
    example=(
        "`mesh 2 'Helmet' primitive 0: 100% of its 800 vertices follow a single joint; DQS and its "
        "compensation equal linear skinning there`."
    ),
)


RULES = (WEIGHT_SUM, NEGATIVE_WEIGHT, JOINT_INDEX_RANGE, INFLUENCE_COUNT, RIGID_BINDING)
