"""Skeletons of the rig writer: how a skin becomes a UsdSkel Skeleton, and authoring it.

:func:`plan_skeleton` picks a skin's frame node, its USD joints (nodes between the frame and the joints included),
their parents-first order and joint paths (:class:`SkeletonPlan`; the mapping is in :mod:`dqtool.io.usd.writer`).
:class:`SkeletonAuthoring`, mixed into the writer, authors the Skeleton prim: rest and bind transforms, the frame's
transform, the per-joint factors that make half-precision scales exact, and the transform of a new prim that
follows a node (sampled when the bound animation moves it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ... import animation as anim
from ...model import Asset
from .values import gf_matrix, identifier, matrix_from_gf, remember_name, remember_names, unique_names, vt_matrices


@dataclass
class SkeletonPlan:
    """How one skin becomes a Skeleton (see the module docstring)."""

    skin: int | None  # None: the joint-less skeleton that only drives blend shapes of unskinned meshes
    frame: int  # node whose world transform is the Skeleton's, -1 for the stage
    nodes: list[int]  # USD joint order
    paths: list[str]  # USD joint paths
    skin_to_usd: np.ndarray  # (J_skin,) USD joint index of each skin joint
    prim_path: str = ""
    meshes: list[tuple[int, str, list[str]]] = field(default_factory=list)  # (node, mesh prim path, shape tokens)
    factors: np.ndarray | None = None  # (J_usd,) half-precision scale compensation, see SkeletonAuthoring._factors

    @property
    def needs_joint_order(self) -> bool:
        """Whether meshes need ``skel:joints`` because the USD order is not the skin's."""
        return len(self.nodes) != len(self.skin_to_usd) or bool(
            np.any(self.skin_to_usd != np.arange(len(self.skin_to_usd)))
        )


def plan_skeleton(asset: Asset, skin_index: int) -> SkeletonPlan:
    """The frame node, USD joints, their order and paths for ``asset.skins[skin_index]``."""
    nodes = asset.nodes
    parents = np.asarray(nodes.parents, dtype=np.int64)
    joints = [int(j) for j in asset.skins[skin_index].joints]
    frame = skeleton_frame(parents, joints)
    members = list(joints)
    seen = set(joints)
    for joint in joints:
        node = int(parents[joint])
        while node != frame and node >= 0 and node not in seen:
            seen.add(node)
            members.append(node)
            node = int(parents[node])
    order = parents_first(members, parents)
    paths = joint_paths(order, parents, nodes.names)
    position = {node: k for k, node in enumerate(order)}
    return SkeletonPlan(skin_index, frame, order, paths, np.array([position[j] for j in joints], dtype=np.int64))


def skeleton_frame(parents: np.ndarray, joints: list[int]) -> int:
    """The deepest node above every joint that is not a joint itself (-1: the stage)."""
    chains = [_chain(parents, j) for j in joints]
    common = []
    for step in zip(*chains):
        if len(set(step)) != 1:
            break
        common.append(step[0])
    joint_set = set(joints)
    while common and common[-1] in joint_set:
        common.pop()
    return common[-1] if common else -1


def _chain(parents: np.ndarray, node: int) -> list[int]:
    """Node indices from the root down to ``node``."""
    chain = []
    while node >= 0:
        chain.append(int(node))
        node = int(parents[node])
    return chain[::-1]


def parents_first(members: list[int], parents: np.ndarray) -> list[int]:
    """``members`` in their given order if every parent comes before its children, else sorted stably by depth."""
    position = {node: k for k, node in enumerate(members)}
    if all(position.get(int(parents[n]), -1) < k for k, n in enumerate(members)):
        return list(members)
    depth = {}
    for node in members:
        depth[node] = sum(1 for ancestor in _chain(parents, node)[:-1] if ancestor in position)
    return sorted(members, key=lambda n: (depth[n], position[n]))


def joint_paths(order: list[int], parents: np.ndarray, names: list[str]) -> list[str]:
    """USD joint paths (``a/b/c``) of ``order``: valid identifiers, unique among siblings."""
    inside = set(order)
    path_of: dict[int, str] = {}
    taken: dict[str, set[str]] = {}
    for node in order:
        parent = int(parents[node])
        prefix = path_of[parent] + "/" if parent in inside else ""
        name = unique_names([identifier(names[node], f"joint{node}")], taken.setdefault(prefix, set()))[0]
        taken[prefix].add(name)
        path_of[node] = prefix + name
    return [path_of[n] for n in order]


class SkeletonAuthoring:
    """The Skeleton prims and prim transforms of :class:`dqtool.io.usd.writer._RigWriter` (which mixes this in).

    Uses the writer's ``asset``, ``stage``, ``settings``, ``bound``, ``from_source``, ``rest_world`` and
    ``warnings``, its ``_source_prim``, and the sampling of :class:`dqtool.io.usd.skelanimation.AnimationAuthoring`.
    """

    def _skeleton(self, plan: SkeletonPlan) -> None:
        from pxr import UsdSkel

        skeleton = UsdSkel.Skeleton.Define(self.stage, plan.prim_path)
        UsdSkel.BindingAPI.Apply(skeleton.GetPrim())
        skeleton.CreateJointsAttr().Set(plan.paths)
        if plan.skin is None:
            return
        remember_name(skeleton.GetPrim(), self.asset.skins[plan.skin].name)
        remember_names(
            skeleton.GetPrim(),
            "dqtool:jointNames",
            [self.asset.nodes.names[n] for n in plan.nodes],
            [p.rsplit("/", 1)[-1] for p in plan.paths],
        )
        frame_world = self._frame_world(plan)
        factors, parent_factors = self._factors(plan)
        rest = anim.local_matrices(self.asset, None, np.zeros(1))[0][plan.nodes]
        rest[:, :3, :] *= parent_factors[:, None, None]
        rest[:, :, :3] /= factors[:, None, None]
        bind = np.linalg.inv(frame_world) @ self._bind_worlds(plan)
        bind[:, :, :3] /= factors[:, None, None]
        skeleton.CreateRestTransformsAttr().Set(vt_matrices(rest))
        skeleton.CreateBindTransformsAttr().Set(vt_matrices(bind))
        if self.from_source and self._source_prim(self.asset.skins[plan.skin]):
            self._check_frame(skeleton.GetPrim(), frame_world)
        elif plan.frame >= 0:
            self._author_transform(skeleton.GetPrim(), plan.frame)

    def _factors(self, plan: SkeletonPlan) -> tuple[np.ndarray, np.ndarray]:
        """Per USD joint ``c`` and its parent's ``c``, ``(J_usd,)`` float64 each, for exact half-precision scales.

        SkelAnimation scales are half3.  A joint listed in a SkelAnimation whose scale is uniform and constant
        over every written sample (a rest scale such as 0.3 that no clip animates) gets a frame ``G_j / c_j``
        with ``c_j = c_parent · s_j / half(c_parent · s_j)``: its USD scale ``half(c_parent · s_j)`` is then exact,
        children's translations are multiplied by ``c_parent``, bindTransforms divided by ``c_j``, so every
        skinning matrix, and so the deformation, is unchanged.  Other joints get ``c_j = c_parent``.
        """
        if plan.factors is None:
            scales: dict[int, list[np.ndarray]] = {}
            for a in range(len(self.asset.animations)):
                joints = self._animated_joints(plan, a)
                if joints:
                    _, (_, _, s, _) = self._sampled(a)
                    for k in joints:
                        scales.setdefault(k, []).append(s[:, plan.nodes[k]])
            parents = np.asarray(self.asset.nodes.parents)
            position = {node: k for k, node in enumerate(plan.nodes)}
            plan.factors = np.ones(len(plan.nodes))
            for k, node in enumerate(plan.nodes):
                inherited = plan.factors[position[int(parents[node])]] if int(parents[node]) in position else 1.0
                plan.factors[k] = inherited
                values = np.concatenate(scales[k]) if k in scales else None
                if values is not None and np.ptp(values) <= 1e-9 * np.abs(values).max():
                    wanted = inherited * float(values.flat[0])
                    if float(np.float16(wanted)) != 0.0:
                        plan.factors[k] = wanted / float(np.float16(wanted))
        parents = np.asarray(self.asset.nodes.parents)
        position = {node: k for k, node in enumerate(plan.nodes)}
        parent_factors = np.array(
            [plan.factors[position[int(parents[n])]] if int(parents[n]) in position else 1.0 for n in plan.nodes]
        )
        return plan.factors, parent_factors

    def _frame_world(self, plan: SkeletonPlan) -> np.ndarray:
        return self.rest_world[plan.frame] if plan.frame >= 0 else np.eye(4)

    def _bind_worlds(self, plan: SkeletonPlan) -> np.ndarray:
        """``(J_usd, 4, 4)`` world bind transform of each USD joint (rest world for joints not in the skin)."""
        worlds = self.rest_world[plan.nodes].copy()
        skin = self.asset.skins[plan.skin]
        worlds[plan.skin_to_usd] = np.linalg.inv(np.asarray(skin.inverse_bind, np.float64))
        return worlds

    def _check_frame(self, prim, frame_world: np.ndarray) -> None:
        """Overwrite a USD input's Skeleton transform with the model's frame when the two differ at rest."""
        from pxr import Usd, UsdGeom

        cache = UsdGeom.XformCache(Usd.TimeCode.EarliestTime())
        world = np.array(cache.GetLocalToWorldTransform(prim), np.float64).T
        if np.allclose(world, frame_world, atol=1e-6 * (1 + np.abs(world).max())):
            return
        parent_world = np.array(cache.GetLocalToWorldTransform(prim.GetParent()), np.float64).T
        op = UsdGeom.Xformable(prim).MakeMatrixXform()
        op.GetAttr().Clear()
        op.Set(gf_matrix(np.linalg.inv(parent_world) @ frame_world))
        self.warnings.append(
            f"{prim.GetPath()}: the skeleton's transform differed from the model's and is replaced by one static matrix"
        )

    def _author_transform(self, prim, node: int) -> None:
        """``xformOp:transform`` of a new prim so that its world is ``node``'s, time-sampled if the bound animation
        moves it: relative to the world of the prim it is added under (an Xform copied from a source may move)."""
        from pxr import Usd, UsdGeom

        op = UsdGeom.Xformable(prim).MakeMatrixXform()
        parent = prim.GetParent()

        def local(world: np.ndarray, code) -> np.ndarray:
            parent_world = matrix_from_gf(UsdGeom.XformCache(code).GetLocalToWorldTransform(parent))
            return np.linalg.inv(parent_world) @ world

        if self.bound is not None and self._moves(node, self.bound):
            codes, worlds = self._dense_worlds(self.bound)
            for code, world in zip(codes, worlds[:, node]):
                op.Set(gf_matrix(local(world, float(code))), float(code))
        else:
            op.Set(gf_matrix(local(self.rest_world[node], Usd.TimeCode.Default())))
        for a in range(len(self.asset.animations)):
            if a != self.bound and self._moves(node, a):
                self.warnings.append(
                    f"{prim.GetPath()}: animation {self.asset.animations[a].name!r} moves this "
                    "prim's transform, which only the bound animation can: that motion is dropped"
                )

    def _moves(self, node: int, animation_index: int) -> bool:
        """Whether the animation has a TRS channel on ``node`` or one of its ancestors."""
        animated = {c.node for c in self.asset.animations[animation_index].channels if c.path != "weights"}
        return any(n in animated for n in _chain(np.asarray(self.asset.nodes.parents), node))
