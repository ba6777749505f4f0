"""Joint order (DQ001, DQ002): the compensation's sign rule reads joint indices, so a joint deeper in the hierarchy
must come later in its skin.  ``dqtool reorder`` (and ``validate --fix``) repair both exactly."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from .core import Finding, Rule, Severity, ValidationContext

REORDER_FIX = "dqtool reorder ASSET -o OUT --order depth"


def check_depth_order(context: ValidationContext) -> Iterator[Finding]:
    """DQ001: within each skin, a joint's index grows with its depth (skipped with ``--order parents-first``)."""
    if context.order != "depth":
        return
    for s, skin in enumerate(context.asset.skins):
        depth = context.skin_depth(s)
        if len(depth) < 2:
            continue
        late = np.flatnonzero(depth[1:] < np.maximum.accumulate(depth)[:-1]) + 1
        if not late.size:
            continue
        j = int(late[0])
        deeper = int(np.argmax(depth[:j]))
        parents = context.joint_parents(s)
        parents_first = bool(np.all(parents < np.arange(len(parents))))
        note = " (parents do come first: the skin is parents-first, not depth-sorted)" if parents_first else ""
        yield Finding(
            f"skin {s}: {late.size} of {len(depth)} joints come after a deeper joint, first "
            f"{context.joint_label(s, j)} (depth {depth[j]}) after {context.joint_label(s, deeper)} "
            f"(depth {depth[deeper]}){note}",
            skin=s,
            joint=j,
            node=int(skin.joints[j]),
            name=context.node_name(int(skin.joints[j])),
            data={"count": int(late.size), "joints": len(depth), "parents_first": parents_first},
        )


DEPTH_ORDER = Rule(
    "DQ001",
    "joint-depth-order",
    Severity.ERROR,
    "joints are not in depth order (a joint farther from the root must have the larger index)",
    REORDER_FIX,
    check_depth_order,
    "The paper's compensation picks its sign from the joint indices: the joint farther from the root must have "
    "the larger index. dqtool's own dqs-bc derives that order from the hierarchy, but runtimes that implement "
    "the paper on the GPU read the indices as stored. Checked as depth order within each skin (ties in any "
    "order). Not checked with --order parents-first.",
    example=(
        "CesiumMan lists its joints parents-first but not by depth: `skin 0: 10 of 19 joints come after a deeper "
        "joint, first joint 5 'Skeleton_arm_joint_L__4_' (depth 3) after joint 4 'Skeleton_neck_joint_2' (depth 4) "
        "(parents do come first: the skin is parents-first, not depth-sorted)`."
    ),
    autofix=(
        "the joints of every skin are put in depth order (a stable sort: joints at the same depth keep their "
        "order), as `dqtool reorder` does; the inverse bind matrices and every `JOINTS_n` value follow, so "
        "every pose is kept."
    ),
)


def check_parents_first(context: ValidationContext) -> Iterator[Finding]:
    """DQ002: within each skin, every joint comes after its parent joint (one finding per skin)."""
    for s, skin in enumerate(context.asset.skins):
        parents = context.joint_parents(s)
        early = np.flatnonzero(parents > np.arange(len(parents)))
        if not early.size:
            continue
        j = int(early[0])
        node = int(skin.joints[j])
        yield Finding(
            f"skin {s}: {early.size} of {len(parents)} joints come before their parent, first "
            f"{context.joint_label(s, j)} before its parent {context.joint_label(s, int(parents[j]))}",
            skin=s,
            joint=j,
            node=node,
            name=context.node_name(node),
            data={"count": int(early.size), "joints": [int(k) for k in early], "parent_joint": int(parents[j])},
        )


PARENTS_FIRST = Rule(
    "DQ002",
    "parent-before-child",
    Severity.ERROR,
    "a joint comes before its parent joint",
    "dqtool reorder ASSET -o OUT (--order parents-first is enough for this rule)",
    check_parents_first,
    "Parents before children is the weaker order the compensation strictly needs for parent/child pairs.",
    example=(
        "a skin listing `LeftForeArm` (joint 2) before its parent `LeftArm` (joint 7): `skin 0: 1 of 9 joints "
        "come before their parent, first joint 2 'LeftForeArm' before its parent joint 7 'LeftArm'`."
    ),
    autofix=(
        "with DQ001 (depth order puts every parent first); with `--order parents-first`, the parents-first "
        "order closest to the old one. Every pose is kept."
    ),
)


RULES = (DEPTH_ORDER, PARENTS_FIRST)
