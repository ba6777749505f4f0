"""The limb axis (DQ003): one signed local axis that runs from every joint toward its child."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from .core import Finding, Limbs, Rule, Severity, ValidationContext


def check_limb_axis(context: ValidationContext) -> Iterator[Finding]:
    """DQ003: every joint's local limb axis runs toward its child (mean or nearest of several; leaves skipped)."""
    axis = context.axis_vector
    reported = np.zeros(0, dtype=np.int64)
    for s, skin in enumerate(context.asset.skins):
        limbs = context.limbs(s)
        angles = limbs.off_axis_degrees(axis)
        flagged = np.flatnonzero(angles > context.tolerance_deg)
        nodes = np.asarray(skin.joints, dtype=np.int64)[flagged]
        once = np.zeros(len(flagged), dtype=bool)
        once[np.unique(nodes, return_index=True)[1]] = True
        once &= ~np.isin(nodes, reported)  # a node shared by several skins is reported once
        reported = np.concatenate([reported, nodes[once]])
        for j in context.first(flagged[once]):
            node = int(skin.joints[j])
            yield Finding(
                f"{context.joint_label(s, int(j))}: local {context.axis} is {angles[j]:.1f} degrees off "
                f"{_limb_target(context, s, int(j), limbs)} (tolerance {context.tolerance_deg:g})",
                fix=f"dqtool align ASSET -o OUT --axis {context.axis}",
                skin=s,
                joint=int(j),
                node=node,
                name=context.node_name(node),
                data={"angle_deg": round(float(angles[j]), 3), "children": int(limbs.child_count[j])},
            )


def _limb_target(context: ValidationContext, skin: int, joint: int, limbs: Limbs) -> str:
    """What the joint's axis should point at, for the message."""
    children = limbs.edge_child[limbs.edge_parent == joint]
    if len(children) == 1:
        child = int(context.asset.skins[skin].joints[children[0]])
        return f"the direction to its child {context.node_name(child)!r}"
    return f"the directions to its {len(children)} children (their mean and each one)"


DQ003_DETAILS = """\
Directions come from the rest pose, in world space: the angle is between the joint's local axis carried to world
space and the direction from the joint to its child joint (children are joints of the same skin; a child sitting on
its joint, closer than 1e-6 of the model size, does not count).

- **One child:** the angle to that child.
- **Several children:** the joint passes when its axis is within the tolerance of the mean of the unit directions
  to its children, or of the direction to any one child.  A Blender bone points at one connected child; the others
  (the legs off the hips, the arms off the chest) sit anywhere, and the mean of spine-up and two legs-down points
  down.  When the children spread so evenly that their mean is shorter than 0.2, only the per-child test applies.
- **Leaves** (no child) have no limb and are not checked.  A leaf's axis still matters to the radius of the
  vertices it dominates (method.md section 3); DQ005 is where a wrong leaf axis shows.
- **`--axis auto`** (the default, as in `pose` and `bake`; give `--axis +y` to hold a rig to one convention)
  tries the six signed axes and keeps the one that puts the largest share of joints with a
  child within the tolerance (ties: smaller mean angle, then `+y +x +z -y -x -z`).  The JSON output has `axis`
  and `axis_fit` (the share per candidate); the text summary says how much of the rig the axis fits.  A low best
  fit (CesiumMan: 14%) means the joint frames follow no common axis: `dqtool align` gives them one.
"""

LIMB_AXIS = Rule(
    "DQ003",
    "limb-axis",
    Severity.ERROR,
    "a joint's limb axis does not run toward its child",
    "dqtool align ASSET -o OUT --axis AXIS",
    check_limb_axis,
    "The compensation needs one signed local axis that runs from every joint toward its child. A joint with "
    "several children passes when the axis is within the tolerance of their mean direction or of one child; "
    "joints without children (leaves) have no limb and are not checked.",
    example=(
        "CesiumMan's joint frames follow no common axis (the best, `+z`, fits 14% of its limbs): `joint 1 "
        "'Skeleton_torso_joint_2': local +z is 90.0 degrees off the direction to its child 'torso_joint_3' "
        "(tolerance 10)`."
    ),
    details=DQ003_DETAILS,
)


RULES = (LIMB_AXIS,)
