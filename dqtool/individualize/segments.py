"""Which bone each measured length scales, and by how much: the node-level plan of a fit.

A node's *segment factor* scales its incoming segment (its translation from its parent).  A length measured
between joints A and B scales every segment on the path between them by ``target / template``, which scales the
distance between A and B by exactly that ratio because bone directions do not change.  Branches that leave a
measured chain and hold no joint of another profile measurement (the other fingers of a measured hand) scale with
the chain; every other segment inside the skeleton takes the global factor ``k`` (set by stature, see
:mod:`dqtool.individualize.fit`); nodes outside the skeleton keep their transforms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model import Asset


@dataclass
class Goal:
    """One target of a fit: a measurement of one side, what the template has and what the patient needs.

    Attributes:
        name, side, kind: the measurement (side ``both`` for an unsided definition).
        nodes: node indices of the definition's ``from`` and ``to`` joints (empty for a height).
        at: a girth's fraction along the bone.
        target_mm, template_mm: the patient's value and the template's, in millimetres.
        joints: the profile joint names, for the report.
        horizontal: an extent measured along the floor.
    """

    name: str
    side: str
    kind: str
    nodes: tuple[int, ...]
    at: float | None
    target_mm: float
    template_mm: float
    joints: tuple[str, ...]
    horizontal: bool = False

    @property
    def ratio(self) -> float:
        return self.target_mm / self.template_mm

    @property
    def label(self) -> str:
        return self.name if self.side == "both" else f"{self.name} ({self.side})"


@dataclass
class SegmentPlan:
    """What the measured lengths ask of each node.

    Attributes:
        factor: ``(Nn,)`` float64 segment factor per node, NaN where unmeasured (it takes the global factor).
        axis_child: ``(Nn,)`` int64 for a node that starts a measured segment, the next node along the chain
            (the bone the fit scales it along); -1 elsewhere.
        in_skeleton: ``(Nn,)`` bool: a skin joint or below one.
        top_joints: node indices of the joints with no joint above them (the skeleton roots, whose translation
            follows the root-motion rule instead of a segment factor).
        owned: per goal label, the nodes whose factor it sets (its chain and the branches that inherit it), so a
            goal whose factor is solved for (an extent) can change it.
    """

    factor: np.ndarray
    axis_child: np.ndarray
    in_skeleton: np.ndarray
    top_joints: list[int]
    owned: dict[str, np.ndarray]

    def set_factor(self, goal: Goal, value: float) -> None:
        self.factor[self.owned[goal.label]] = value

    def factors(self, k: float) -> np.ndarray:
        """``(Nn,)`` float64 segment factor of every node, unmeasured skeleton segments at ``k``, others at 1."""
        out = np.where(np.isnan(self.factor), k, self.factor)
        out[~self.in_skeleton] = 1.0
        out[self.top_joints] = 1.0
        return out


def ancestors(parents: np.ndarray, node: int) -> list[int]:
    """``node`` and its ancestors, nearest first."""
    chain = [node]
    while parents[chain[-1]] >= 0:
        chain.append(int(parents[chain[-1]]))
    return chain


def chain_between(parents: np.ndarray, a: int, b: int) -> tuple[list[int], bool]:
    """The nodes whose incoming segment lies on the path between ``a`` and ``b``, and whether one of them is an
    ancestor of the other (a straight chain down the hierarchy, listed from the top down)."""
    up_a, up_b = ancestors(parents, a), ancestors(parents, b)
    if a in up_b:
        return list(reversed(up_b[: up_b.index(a)])), True
    if b in up_a:
        return list(reversed(up_a[: up_a.index(b)])), True
    common = next(n for n in up_a if n in up_b) if set(up_a) & set(up_b) else None
    if common is None:
        raise InputError(f"joints {a} and {b} are in different hierarchies")
    return up_a[: up_a.index(common)] + up_b[: up_b.index(common)], False


def subtree(children: list[list[int]], node: int) -> list[int]:
    out, stack = [], [node]
    while stack:
        n = stack.pop()
        out.append(n)
        stack.extend(children[n])
    return out


def skeleton_flags(asset: Asset) -> tuple[np.ndarray, list[int]]:
    """``(in_skeleton (Nn,) bool, top_joints)``."""
    parents = asset.nodes.parents
    joints = {int(n) for skin in asset.skins for n in skin.joints}
    inside = np.zeros(len(parents), dtype=bool)
    top = []
    for node in range(len(parents)):
        chain = ancestors(parents, node)
        inside[node] = any(n in joints for n in chain)
        if node in joints and not any(n in joints for n in chain[1:]):
            top.append(node)
    return inside, top


def plan_segments(asset: Asset, lengths: list[Goal], profile_nodes: set[int]) -> SegmentPlan:
    """The segment plan of the measured ``lengths`` (and extents: their chains start at the target's ratio).

    Args:
        profile_nodes: every node any definition of the profile names (branches holding one do not inherit).

    Raises:
        InputError: two measurements set the same segment, or a measured chain leaves the skeleton.
    """
    parents = asset.nodes.parents
    count = len(parents)
    children: list[list[int]] = [[] for _ in range(count)]
    for node, parent in enumerate(parents):
        if parent >= 0:
            children[int(parent)].append(node)
    in_skeleton, top = skeleton_flags(asset)
    factor = np.full(count, np.nan)
    axis_child = np.full(count, -1, dtype=np.int64)
    owner: dict[int, str] = {}
    straight_chains = []
    for goal in lengths:
        chain, straight = chain_between(parents, *goal.nodes)
        for node in chain:
            if node in owner and owner[node] != goal.label:
                raise InputError(
                    f"{owner[node]} and {goal.label} both set the length of the bone to "
                    f"{asset.nodes.names[node]!r}: give one of them"
                )
            if not in_skeleton[node] or node in top:
                raise InputError(f"{goal.label}: the bone to {asset.nodes.names[node]!r} is not inside the skeleton")
            owner[node] = goal.label
            factor[node] = goal.ratio
        if straight:
            path = [int(parents[chain[0]])] + chain
            axis_child[path[:-1]] = path[1:]
            straight_chains.append((goal, path))
    owned = {label: [n for n, o in owner.items() if o == label] for label in set(owner.values())}
    for goal, path in straight_chains:
        owned[goal.label] += _inherit_branches(children, path, goal.ratio, factor, profile_nodes)
    return SegmentPlan(
        factor,
        axis_child,
        in_skeleton,
        top,
        {label: np.array(sorted(nodes), dtype=np.int64) for label, nodes in owned.items()},
    )


def _inherit_branches(
    children: list[list[int]], path: list[int], ratio: float, factor: np.ndarray, profile_nodes: set[int]
) -> list[int]:
    on_path, inherited = set(path), []
    for node in path[:-1]:
        for child in children[node]:
            if child in on_path:
                continue
            branch = subtree(children, child)
            if not (set(branch) & profile_nodes) and np.isnan(factor[branch]).all():
                factor[branch] = ratio
                inherited += branch
    return inherited
