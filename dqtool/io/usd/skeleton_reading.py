"""SkelRoots and Skeletons of the stage reader: a SkelRoot's node, each Skeleton's node and its joints as nodes
(rest transforms, or bind transforms made local), and the skin whose inverse binds they give.

:class:`SkeletonReading`, mixed into :class:`dqtool.io.usd.reader._StageReader`, refuses joint paths that are not
relative prim paths or given twice, an invalid joint hierarchy, bind or rest transforms of the wrong count, not
finite or singular; :class:`SkeletonRecord` is what the rest of the reader needs to know about one Skeleton.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from ...mathx.matrices import singular_transforms
from ...model import Skin
from .values import (
    descendants,
    display_name,
    first_unusable_row,
    local_from_skel_space,
    matrices_from_gf,
    remembered,
    unusable,
)

# A joint path of ASCII identifiers ("root/elbow"), valid without asking Sdf; others are checked by Sdf.
_PLAIN_JOINT_PATH = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


@dataclass
class SkeletonRecord:
    """What the rest of the reader needs to know about one Skeleton."""

    path: str
    node: int
    skin: int | None
    joint_paths: list[str]
    joint_nodes: list[int]
    animation_path: str | None
    rest_world: np.ndarray  # (4, 4) skeleton world transform at rest
    meshes: list[tuple[int, list[str]]] = field(default_factory=list)  # (mesh node, its skel:blendShapes)


class SkeletonReading:
    """The SkelRoots and Skeletons of the stage reader (which mixes this in).

    It uses the reader's ``stage``, ``predicate``, ``nodes``, ``warn``, ``fail`` and ``refuse_non_finite``, ``skins``, ``skeletons``, ``add_prim_node`` and
    (for each skinning target) ``_read_skinning_target`` (:class:`dqtool.io.usd.skin_reading.SkinReading`).
    """

    def _read_skel_root(self, root_prim) -> None:
        """The SkelRoot's node, its Skeletons, and its skinning targets in prim order."""
        from pxr import UsdSkel

        root = UsdSkel.Root(root_prim)
        cache = UsdSkel.Cache()
        cache.Populate(root, self.predicate)
        root_node, root_world = self.add_prim_node(root_prim, -1, np.eye(4), "SkelRoot")
        order = {str(prim.GetPath()): k for k, prim in enumerate(descendants(root_prim, self.predicate))}
        targets = []
        for binding in cache.ComputeSkelBindings(root, self.predicate):
            record = self._skeleton(binding.GetSkeleton(), cache, root_prim, root_node, root_world)
            targets += [(query, record) for query in binding.GetSkinningTargets()]
        for prim in descendants(root_prim, self.predicate):
            if prim.IsA(UsdSkel.Skeleton):
                self._skeleton(UsdSkel.Skeleton(prim), cache, root_prim, root_node, root_world)
        targets.sort(key=lambda item: order.get(str(item[0].GetPrim().GetPath()), len(order)))
        for query, record in targets:
            self._read_skinning_target(query, record)

    def _skeleton(self, skeleton, cache, root_prim, root_node: int, root_world: np.ndarray) -> SkeletonRecord:
        """The record of a Skeleton, reading it (nodes, skin) the first time it is met."""
        prim = skeleton.GetPrim()
        key = str(prim.GetPath())
        if key in self.skeletons:
            return self.skeletons[key]
        inside = prim.GetPath().HasPrefix(root_prim.GetPath())
        parent, parent_world = (root_node, root_world) if inside else (-1, np.eye(4))
        node, world = self.add_prim_node(prim, parent, parent_world, "Skeleton")
        joint_paths = [str(j) for j in (skeleton.GetJointsAttr().Get() or [])]
        query = cache.GetSkelQuery(skeleton)
        anim_query = query.GetAnimQuery() if query else None
        anim_path = str(anim_query.GetPrim().GetPath()) if anim_query else None
        record = SkeletonRecord(key, node, None, joint_paths, [], anim_path, world)
        self.skeletons[key] = record
        if not joint_paths:
            self.warn(f"{key}: skeleton has no joints: no skin")
            return record
        self._read_joints(skeleton, record)
        return record

    def _read_joints(self, skeleton, record: SkeletonRecord) -> None:
        from pxr import UsdSkel, Vt

        path = record.path
        joints = record.joint_paths
        self._check_joint_paths(joints, path)
        topology = UsdSkel.Topology(Vt.TokenArray(joints))
        valid, reason = topology.Validate()
        if not valid:
            raise self.fail(path, f"invalid joint hierarchy: {reason}")
        parents = np.array(topology.GetParentIndices(), dtype=np.int64)
        bind = self._joint_matrices(skeleton.GetBindTransformsAttr(), len(joints), path, "bindTransforms")
        if bind is None:
            raise self.fail(path, "skeleton has joints but no bindTransforms")
        rest = self._joint_matrices(skeleton.GetRestTransformsAttr(), len(joints), path, "restTransforms")
        if rest is None:
            rest = local_from_skel_space(bind, parents)
            self.warn(
                f"{path}: no restTransforms: the rest pose is the bind pose (UsdSkel itself cannot apply an "
                "animation that leaves joints out to such a skeleton)"
            )
        singular = np.flatnonzero(singular_transforms(bind))
        if len(singular):
            raise self.fail(path, f"bindTransforms of joint {int(singular[0])} ({joints[singular[0]]}) is singular")
        names = remembered(skeleton.GetPrim(), "dqtool:jointNames", [j.rsplit("/", 1)[-1] for j in joints])
        first = len(self.nodes.names)  # the joints become nodes first, first + 1, ... in joint order
        joint_parents = np.where(parents < 0, record.node, first + parents)
        self.nodes.extend(names, joint_parents, rest, [{"usd:joint": joint, "usd:skeleton": path} for joint in joints])
        record.joint_nodes = list(range(first, first + len(joints)))
        record.skin = len(self.skins)
        self.skins.append(
            Skin(
                name=display_name(skeleton.GetPrim()),
                joints=np.array(record.joint_nodes, dtype=np.int64),
                inverse_bind=np.linalg.inv(record.rest_world @ bind),
                skeleton=record.node,
                extras={"usd:path": path, "usd:animationSource": record.animation_path},
            )
        )

    def _check_joint_paths(self, joints: list[str], path: str) -> None:
        """Every joint a relative prim path (``root/elbow``), none twice: UsdSkel would warn about an ill-formed one
        and read the skeleton without it, so the rig would silently lose joints."""
        from pxr import Sdf

        for j, joint in enumerate(joints):
            if _PLAIN_JOINT_PATH.fullmatch(joint):  # most joints: a regular expression is 100 times faster than Sdf
                continue
            valid, reason = Sdf.Path.IsValidPathString(joint)
            if not valid or joint.startswith("/") or ".." in joint.split("/") or not Sdf.Path(joint).IsPrimPath():
                why = re.sub(r"^Ill-formed SdfPath <.*?> ", "", reason) if reason else "not a relative prim path"
                raise self.fail(
                    path,
                    f"joint {j} {joint!r}: not a valid joint path ({why}); joints are relative prim "
                    "paths such as 'root/elbow'",
                )
        if len(set(joints)) != len(joints):
            first: dict[str, int] = {}
            for j, joint in enumerate(joints):
                if joint in first:
                    raise self.fail(path, f"joints {first[joint]} and {j} are both {joint!r}: duplicate joint paths")
                first[joint] = j

    def _joint_matrices(self, attr, count: int, path: str, name: str) -> np.ndarray | None:
        """``(J, 4, 4)`` from a matrix4d[] attribute, None when not authored; wrong length or a value that is not
        finite is an error."""
        value = attr.Get() if attr else None
        if value is None or len(value) == 0:
            return None
        if len(value) != count:
            raise self.fail(path, f"{name} has {len(value)} matrices for {count} joints")
        matrices = matrices_from_gf(value)
        bad = first_unusable_row(matrices)
        if bad is not None:
            raise self.fail(path, f"{name} of joint {bad} is {unusable(matrices[bad])}")
        return matrices
