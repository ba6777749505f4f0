"""Animation (DQ006): DQS and its compensation are rigid, so no animation may scale a joint non-uniformly."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from .core import Finding, Rule, Severity, ValidationContext

# DQ006: scale components differing by more than this (relative to the largest) make a scale key non-uniform.
UNIFORM_SCALE_TOLERANCE = 1e-4


def check_animated_scale(context: ValidationContext) -> Iterator[Finding]:
    """DQ006: no animation scales a joint (or an ancestor of one) non-uniformly."""
    relevant = _joints_and_ancestors(context)
    for a, animation in enumerate(context.asset.animations):
        for c, channel in enumerate(animation.channels):
            if channel.path != "scale" or channel.node not in relevant:
                continue
            keys = np.asarray(channel.key_values, dtype=np.float64).reshape(len(channel.times), -1)
            magnitude = np.maximum(np.abs(keys).max(axis=1), 1e-12)
            uneven = (keys.max(axis=1) - keys.min(axis=1)) / magnitude > UNIFORM_SCALE_TOLERANCE
            if not uneven.any():
                continue
            k = int(np.argmax(uneven))
            value = ", ".join(f"{v:.4g}" for v in keys[k])
            title = f" {animation.name!r}" if animation.name else ""
            yield Finding(
                f"animation {a}{title} scales {relevant[channel.node]} non-uniformly at {int(uneven.sum())} of "
                f"{len(keys)} keys (first at {float(channel.times[k]):.3f} s: ({value}))",
                animation=a,
                channel=c,
                node=channel.node,
                name=context.node_name(channel.node),
                time=float(channel.times[k]),
                data={"keys": int(uneven.sum())},
            )


def _joints_and_ancestors(context: ValidationContext) -> dict[int, str]:
    """Label of every node whose transform moves a joint: the joints and their ancestors."""
    nodes = context.asset.nodes
    joints = {int(n) for skin in context.asset.skins for n in skin.joints}
    labels = {}
    for node in joints:
        labels[node] = f"joint {context.node_name(node)!r} (node {node})"
        ancestor = int(nodes.parents[node])
        while ancestor >= 0 and ancestor not in labels:
            if ancestor not in joints:
                labels[ancestor] = f"node {ancestor} {context.node_name(ancestor)!r} (an ancestor of the skeleton)"
            ancestor = int(nodes.parents[ancestor])
    return labels


ANIMATED_SCALE = Rule(
    "DQ006",
    "animated-scale",
    Severity.WARNING,
    "an animation scales a joint non-uniformly",
    "remove the scale keys or bake them into the mesh in the DCC tool; DQS and its compensation are rigid",
    check_animated_scale,
    help=(
        "Dual quaternions carry rotation and translation only: a non-uniform scale key on a joint (or on an "
        "ancestor of the skeleton) is dropped by DQS and distorts the compensation's radii."
    ),
    example=(
        "`animation 0 'Walk' scales joint 'Hips' (node 3) non-uniformly at 12 of 40 keys (first at 0.500 s: "
        "(1, 1.2, 1))`."
    ),
)


RULES = (ANIMATED_SCALE,)
