"""The stage's timeline, for :mod:`dqtool.io.usd.reader`: SkelAnimations, blend shape weights, animated prim transforms.

What the input gate refuses here, one line each naming the prim, the attribute, the time code and the joint:
a time code that is not finite (or that, in seconds, no file can hold), an attribute with more time samples than
``MAX_FRAMES``, a prim transform sampled at every time code over more than ``MAX_FRAMES`` of them (the ceilings a
bake samples under, :mod:`dqtool.animation`), duplicate animated joints, translations, rotations, scales and blend
shape weights that are not finite, and zero quaternions (no rotation they could mean).  A non-unit quaternion is
normalised with one warning line.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ...animation import MAX_FRAMES
from ...mathx import quat
from ...model import Animation, Channel
from .values import MAX_MAGNITUDE, display_name, first_unusable_row, matrix_from_gf, unusable

if TYPE_CHECKING:
    from .reader import SkeletonRecord

QUATERNION_TOLERANCE = 1e-6
EXACT_TRS = 1e-9
_FLOAT32_MAX = float(np.finfo(np.float32).max)


class AnimationReader:
    """The animation part of the stage reader (``_StageReader`` mixes it in): it uses the reader's ``stage``,
    ``tcps``, ``interpolation``, ``start_code``, ``nodes``, ``node_prims``, ``skeletons``, ``warn`` and ``fail``."""

    def _timeline(self) -> list[Animation]:
        """The stage's timeline as one Animation, then the unbound SkelAnimation children of Skeletons, one
        Animation per prim name (so a clip written for several skeletons comes back as one)."""
        from pxr import UsdSkel

        channels: list[Channel] = []
        sources: list[str] = []
        extra: dict[str, Animation] = {}
        for record in self.skeletons.values():
            if record.animation_path:
                channels += self._skel_animation_channels(record.animation_path, record)
                sources.append(record.animation_path)
            for child in self.stage.GetPrimAtPath(record.path).GetChildren():
                path = str(child.GetPath())
                if child.IsA(UsdSkel.Animation) and path != record.animation_path:
                    name = display_name(child)
                    clip = extra.setdefault(name, Animation(name, [], {"usd:animationSources": []}))
                    clip.channels += self._skel_animation_channels(path, record)
                    clip.extras["usd:animationSources"].append(path)
        channels += self._xform_channels()
        timeline = []
        if channels:
            names = {display_name(self.stage.GetPrimAtPath(source)) for source in sources}
            name = names.pop() if len(names) == 1 else "timeline"
            timeline.append(Animation(name, channels, extras={"usd:animationSources": sources}))
        return timeline + [clip for clip in extra.values() if clip.channels]

    def _skel_animation_channels(self, anim_path: str, record: SkeletonRecord) -> list[Channel]:
        from pxr import UsdSkel

        anim = UsdSkel.Animation(self.stage.GetPrimAtPath(anim_path))
        if not anim:
            self.warn(f"{anim_path}: animation source is not a SkelAnimation: ignored")
            return []
        channels = self._joint_channels(anim, record) if record.joint_nodes else []
        return channels + self._blend_shape_channels(anim, record)

    def _joint_channels(self, anim, record: SkeletonRecord) -> list[Channel]:
        where = anim.GetPath()
        joints = [str(j) for j in (anim.GetJointsAttr().Get() or [])]
        if not joints:
            return []
        self._refuse_duplicate_joints(joints, where)
        position = {joint: j for j, joint in enumerate(record.joint_paths)}
        unknown = [j for j in joints if j not in position]
        if unknown:
            self.warn(
                f"{where}: {len(unknown)} animated joints are not in {record.path} (e.g. {unknown[0]!r}): ignored"
            )
        attributes = {
            "translation": anim.GetTranslationsAttr(),
            "rotation": anim.GetRotationsAttr(),
            "scale": anim.GetScalesAttr(),
        }
        sampled = {}
        for path, attr in attributes.items():
            keys, values = self._samples(attr, joints, "joint", 4 if path == "rotation" else 3)
            if keys is None:
                self.warn(
                    f"{where}: {attr.GetName()} missing or not one value per joint: UsdSkel ignores the "
                    "joint transforms of this animation, and so does dqtool"
                )
                return []
            sampled[path] = (keys, values)
        sampled["rotation"] = (sampled["rotation"][0], self._unit_rotations(*sampled["rotation"], joints, where))
        channels = []
        for k, joint in enumerate(joints):
            if joint not in position:
                continue
            node = record.joint_nodes[position[joint]]
            for path, (keys, values) in sampled.items():
                channels.append(Channel(node, path, keys / self.tcps, values[:, k].copy(), self.interpolation))
        return channels

    def _samples(self, attr, labels: list[str], kind: str, width: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``(time codes (T,), values (T, len(labels), width) float64)`` of an array attribute holding one value per
        label (joint or blend shape); (None, None) if unusable.

        Raises:
            InputError: more time samples than ``MAX_FRAMES``, a time code or a value that is not finite.
        """
        if not attr or not attr.HasAuthoredValue():
            return None, None
        if attr.GetNumTimeSamples() > MAX_FRAMES:
            raise self.fail(
                attr.GetPrim().GetPath(),
                f"{attr.GetName()} has {attr.GetNumTimeSamples()} time "
                f"samples, above the ceiling of {MAX_FRAMES} dqtool reads",
            )
        codes = [float(t) for t in attr.GetTimeSamples()]
        values = [attr.Get(t) for t in codes] if codes else [attr.Get()]
        if any(v is None or len(v) != len(labels) for v in values):
            return None, None
        keys = np.array(codes if codes else [self.start_code], dtype=np.float64)
        self.check_time_codes(keys, attr.GetPrim().GetPath(), attr.GetName())
        values = np.array([np.array(v, dtype=np.float64).reshape(len(labels), width) for v in values])
        bad = np.argwhere(~(np.abs(values) <= MAX_MAGNITUDE).all(axis=-1))
        if len(bad):
            frame, k = bad[0]
            raise self.fail(
                attr.GetPrim().GetPath(),
                f"{attr.GetName()} (time code {keys[frame]:g}, {kind} {int(k)} "
                f"{labels[k]!r}): {unusable(values[frame, k])}",
            )
        return keys, values

    def check_time_codes(self, codes: np.ndarray, prim_path, name: str) -> None:
        """Refuse time codes that are not finite, or whose time in seconds (code / timeCodesPerSecond) no file can
        hold (beyond float32, as glTF stores key times)."""
        seconds = np.abs(codes) / self.tcps
        bad = np.flatnonzero(~(seconds <= _FLOAT32_MAX))  # NaN too
        if len(bad):
            raise self.fail(
                prim_path,
                f"{name}: time code {codes[bad[0]]:g} at {self.tcps:g} time codes per second "
                "is not a time dqtool can hold (not finite, or beyond 3.4e38 s)",
            )

    def _refuse_duplicate_joints(self, joints: list[str], where) -> None:
        first: dict[str, int] = {}
        for k, joint in enumerate(joints):
            if joint in first:
                raise self.fail(
                    where, f"joints {k} and {first[joint]} are both {joint!r}: each joint may be animated once"
                )
            first[joint] = k

    def _unit_rotations(self, codes: np.ndarray, rotations: np.ndarray, joints: list[str], where) -> np.ndarray:
        """``(T, J, 4)`` unit quaternions: zero ones refused, others normalised (one warning line for them all)."""
        norms = np.linalg.norm(rotations, axis=-1)
        zero = np.argwhere(norms == 0)
        if len(zero):
            frame, k = zero[0]
            raise self.fail(
                where,
                f"rotations (time code {codes[frame]:g}, joint {int(k)} {joints[k]!r}): a zero "
                "quaternion, which is no rotation",
            )
        off = np.abs(norms - 1.0) > QUATERNION_TOLERANCE
        if off.any():
            self.warn(
                f"{where}: {int(off.sum())} joint rotations were not unit quaternions (normalised; UsdSkel "
                "would have scaled the joints)"
            )
        return quat.normalize(rotations)

    def _blend_shape_channels(self, anim, record: SkeletonRecord) -> list[Channel]:
        names = [str(n) for n in (anim.GetBlendShapesAttr().Get() or [])]
        if not names or not record.meshes:
            return []
        keys, values = self._samples(anim.GetBlendShapeWeightsAttr(), names, "blend shape", 1)
        if keys is None:
            self.warn(f"{anim.GetPath()}: blendShapeWeights missing or not one weight per blend shape: ignored")
            return []
        values = values[..., 0]
        column = {name: k for k, name in enumerate(names)}
        channels = []
        for node, shapes in record.meshes:
            weights = np.zeros((len(keys), len(shapes)))
            for s, shape in enumerate(shapes):
                if shape in column:
                    weights[:, s] = values[:, column[shape]]
            channels.append(Channel(node, "weights", keys / self.tcps, weights, self.interpolation))
        return channels

    def _xform_channels(self) -> list[Channel]:
        """TRS channels of SkelRoot, Skeleton and rigid mesh nodes whose prims' transforms are time-sampled, keyed at
        every time sample and every integer time code between (exact there, LINEAR/slerp in between)."""
        from pxr import UsdGeom

        channels = []
        for node, (path, parent) in self.node_prims.items():
            prim = self.stage.GetPrimAtPath(path)
            codes = self._xform_codes(prim)
            if len(codes) < 2:
                continue
            local = []
            for code in codes:
                cache = UsdGeom.XformCache(code)
                world = matrix_from_gf(cache.GetLocalToWorldTransform(prim))
                parent_path = self.nodes.extras[parent].get("usd:path") if parent >= 0 else None
                parent_world = (
                    matrix_from_gf(cache.GetLocalToWorldTransform(self.stage.GetPrimAtPath(parent_path)))
                    if parent_path
                    else np.eye(4)
                )
                both = np.stack([world, parent_world])
                if first_unusable_row(both) is not None:
                    raise self.fail(path, f"transform at time code {code:g} is {unusable(both)}")
                local.append(np.linalg.inv(parent_world) @ world)
            translation, rotation, scale = quat.decompose(np.array(local))
            times = np.array(codes) / self.tcps
            for name, values in (("translation", translation), ("rotation", rotation), ("scale", scale)):
                if np.ptp(values, axis=0).max() > EXACT_TRS:
                    channels.append(Channel(node, name, times, values, self.interpolation))
        return channels

    def _xform_codes(self, prim) -> list[float]:
        """The time codes a prim's transform is sampled at: its (and its ancestors') time samples and, as USD
        interpolates each xformOp on its own (Euler angles, matrices), every integer time code between.

        Raises:
            InputError: a time code that is not finite, or more than ``MAX_FRAMES`` of them.
        """
        codes = sorted(xform_time_samples(prim))
        if len(codes) < 2:
            return codes
        self.check_time_codes(np.array(codes), prim.GetPath(), "transform")
        between = np.floor(codes[-1]) - np.ceil(codes[0]) + 1
        if len(codes) + between > MAX_FRAMES:
            raise self.fail(
                prim.GetPath(),
                f"transform sampled from time code {codes[0]:g} to {codes[-1]:g}: "
                f"{len(codes) + between:.0f} time codes to read, above the ceiling of "
                f"{MAX_FRAMES} dqtool samples",
            )
        return sorted(set(codes) | set(np.arange(np.ceil(codes[0]), np.floor(codes[-1]) + 1).tolist()))


def xform_time_samples(prim) -> set[float]:
    """Time codes at which the transform of ``prim`` or an ancestor is sampled."""
    from pxr import UsdGeom

    codes: set[float] = set()
    while prim and not prim.IsPseudoRoot():
        xformable = UsdGeom.Xformable(prim)
        if xformable:
            codes.update(float(t) for t in xformable.GetTimeSamples())
        prim = prim.GetParent()
    return codes
