"""SkelAnimations of the rig writer: the model's animations sampled at USD time codes and authored.

:class:`AnimationAuthoring`, mixed into the writer, samples each animation at the keys of its channels (and at every
integer time code where STEP or CUBICSPLINE keys need it, up to the ``MAX_FRAMES`` ceiling), writes one
SkelAnimation per animation that moves a skeleton's joints or blend shapes, and binds one of them.
"""

from __future__ import annotations

import numpy as np

from ... import animation as anim
from ...animation import MAX_FRAMES
from ...errors import InputError
from .skeleton import SkeletonPlan
from .values import remember_name, snap_time_codes, vt_array

HALF_SCALE_TOLERANCE = 1e-4


class AnimationAuthoring:
    """The time sampling and SkelAnimation prims of :class:`dqtool.io.usd.writer._RigWriter` (which mixes this in).

    Uses the writer's ``asset``, ``stage``, ``settings``, ``bound``, ``from_source``, ``samples`` (the cache of
    sampled animations) and ``warnings``, its ``_new_child``, and ``_factors`` of
    :class:`dqtool.io.usd.skeleton.SkeletonAuthoring`.
    """

    # ------------------------------------------------------------------------------------------- sampling

    def _sampled(self, animation_index: int) -> tuple[np.ndarray, tuple]:
        """``(time codes (T,), (t (T, Nn, 3), r (T, Nn, 4), s (T, Nn, 3), worlds (T, Nn, 4, 4)))`` at every key
        of the animation, cached."""
        if animation_index not in self.samples:
            animation = self.asset.animations[animation_index]
            codes = self._time_codes(animation.channels)
            curved = [c for c in animation.channels if c.interpolation != "LINEAR" and len(c.times) > 1]
            if curved:
                self.warnings.append(
                    f"animation {animation.name!r}: {len(curved)} STEP/CUBICSPLINE channels "
                    "resampled at every time code (USD interpolates linearly between them)"
                )
            times = codes / self.settings.time_codes_per_second
            t, r, s = anim.local_trs(self.asset, animation_index, times)
            worlds = anim.global_matrices(self.asset, animation_index, times)
            self.samples[animation_index] = (codes, (t, r, s, worlds))
        return self.samples[animation_index]

    def _dense_worlds(self, animation_index: int) -> tuple[np.ndarray, np.ndarray]:
        """``(time codes (T,), world transforms (T, Nn, 4, 4))`` at every key and every integer time code between.

        A prim transform is interpolated element-wise by USD, so a moving frame (the product of animated joints
        above it) is sampled densely to be right at every frame, not only at the keys.
        """
        key = -1 - animation_index
        if key not in self.samples:
            keys = self._sampled(animation_index)[0]
            name = f"animation {animation_index} {self.asset.animations[animation_index].name!r}"
            codes = snap_time_codes(np.concatenate([keys, self._every_time_code(keys[0], keys[-1], name)]))
            codes = codes[(codes >= keys[0]) & (codes <= keys[-1])]
            times = codes / self.settings.time_codes_per_second
            self.samples[key] = (codes, anim.global_matrices(self.asset, animation_index, times))
        return self.samples[key]

    def _time_codes(self, channels) -> np.ndarray:
        """``(T,)`` time codes of ``channels``: every key, plus every integer code where STEP/CUBICSPLINE keys need
        resampling (empty without channels)."""
        tcps = self.settings.time_codes_per_second
        codes = [np.asarray(c.times, np.float64) * tcps for c in channels if len(c.times)]
        for channel in channels:
            if channel.interpolation != "LINEAR" and len(channel.times) > 1:
                start, end = channel.times[0] * tcps, channel.times[-1] * tcps
                name = f"node {channel.node} {channel.path} ({channel.interpolation})"
                codes.append(self._every_time_code(start, end, name))
        return snap_time_codes(np.concatenate(codes)) if codes else np.zeros(0)

    def _every_time_code(self, start: float, end: float, what: str) -> np.ndarray:
        """``(T,)`` float64 integer time codes from ``start`` to ``end``, at most ``MAX_FRAMES`` of them (the bake
        ceiling: a long animation must not make the writer sample for ever).

        Raises:
            InputError: naming the input and ``what`` (the animation or channel) when there would be more.
        """
        count = np.floor(end) - np.ceil(start) + 1
        if not count <= MAX_FRAMES:
            raise InputError(
                f"{what}: sampling every time code from {start:g} to {end:g} makes {count:.0f} USD "
                f"samples, above the ceiling of {MAX_FRAMES} dqtool writes",
                self.asset.source_path,
            )
        return np.arange(np.ceil(start), np.floor(end) + 1)

    def _path_samples(self, a: int, nodes: list[int], paths: tuple[str, ...]) -> np.ndarray:
        """``(T_path,)`` indices into the animation's time codes where ``nodes`` have keys for ``paths`` (each
        SkelAnimation attribute keeps its own time samples); the first code when there are none."""
        codes = self._sampled(a)[0]
        wanted = set(nodes)
        own = self._time_codes([c for c in self.asset.animations[a].channels if c.node in wanted and c.path in paths])
        if len(own) == 0:
            return np.zeros(1, dtype=np.int64)
        return np.clip(np.searchsorted(codes, own - 1e-9), 0, len(codes) - 1)

    def _bound_codes(self) -> np.ndarray:
        return self._sampled(self.bound)[0] if self.bound is not None else np.zeros(0)

    # ------------------------------------------------------------------------------------------ animations

    def _animations(self, plan: SkeletonPlan) -> None:
        """One SkelAnimation per animation that moves this skeleton's joints or blend shapes; bind one."""
        from pxr import UsdSkel

        binding = UsdSkel.BindingAPI.Apply(self.stage.GetPrimAtPath(plan.prim_path))
        source = None
        for a, animation in enumerate(self.asset.animations):
            joints = self._animated_joints(plan, a)
            shapes = self._animated_shapes(plan, a)
            if not joints and not shapes:
                continue
            path = self._animation_path(plan, a)
            skel_anim = UsdSkel.Animation.Define(self.stage, path)
            remember_name(skel_anim.GetPrim(), animation.name)
            self._author_animation(skel_anim, plan, a, joints, shapes)
            if a == self.bound:
                source = path
        relationship = binding.CreateAnimationSourceRel()
        if source:
            relationship.SetTargets([source])
        elif self.from_source:
            relationship.ClearTargets(True)

    def _animated_joints(self, plan: SkeletonPlan, a: int) -> list[int]:
        animated = {c.node for c in self.asset.animations[a].channels if c.path != "weights"}
        return [k for k, node in enumerate(plan.nodes) if node in animated]

    def _animated_shapes(self, plan: SkeletonPlan, a: int) -> bool:
        nodes = {node for node, _, _ in plan.meshes}
        moving = any(c.node in nodes and c.path == "weights" for c in self.asset.animations[a].channels)
        return moving or any(self._default_weights(node).any() for node in nodes)

    def _default_weights(self, node: int) -> np.ndarray:
        return anim.morph_weights(self.asset, node, None, np.zeros(1))[0]

    def _animation_path(self, plan: SkeletonPlan, a: int) -> str:
        """The input's SkelAnimation prim of this skeleton when rewriting it, else a new child of the Skeleton."""
        animation = self.asset.animations[a]
        if self.from_source and plan.skin is not None:
            own = {str(c.GetPath()) for c in self.stage.GetPrimAtPath(plan.prim_path).GetChildren()}
            own.add(self.asset.skins[plan.skin].extras.get("usd:animationSource"))
            for path in animation.extras.get("usd:animationSources", []):
                if path in own and self.stage.GetPrimAtPath(path):
                    return path
        return self._new_child(plan.prim_path, animation.name or f"Animation{a}")

    def _author_animation(self, skel_anim, plan: SkeletonPlan, a: int, joints: list[int], shapes: bool) -> None:
        for attr in (
            skel_anim.CreateTranslationsAttr(),
            skel_anim.CreateRotationsAttr(),
            skel_anim.CreateScalesAttr(),
            skel_anim.CreateBlendShapeWeightsAttr(),
        ):
            attr.Clear()
        codes, (t, r, s, _) = self._sampled(a)
        nodes = [plan.nodes[k] for k in joints]
        skel_anim.CreateJointsAttr().Set([plan.paths[k] for k in joints])
        if joints:
            factors, parent_factors = self._factors(plan)
            translations = t[:, nodes] * parent_factors[joints][None, :, None]
            scales = s[:, nodes] * (parent_factors[joints] / factors[joints])[None, :, None]
            self._check_half_scales(scales, skel_anim.GetPath())
            for attr, kind, values, path in (
                (skel_anim.GetTranslationsAttr(), "Vec3f", translations, "translation"),
                (skel_anim.GetRotationsAttr(), "Quatf", r[:, nodes], "rotation"),
                (skel_anim.GetScalesAttr(), "Vec3h", scales, "scale"),
            ):
                for f in self._path_samples(a, nodes, (path,)):
                    attr.Set(vt_array(kind, values[f]), float(codes[f]))
        if shapes:
            skel_anim.CreateBlendShapesAttr().Set([token for _, _, tokens in plan.meshes for token in tokens])
            frames = self._path_samples(a, [node for node, _, _ in plan.meshes], ("weights",))
            times = codes[frames] / self.settings.time_codes_per_second
            weights = np.concatenate(
                [anim.morph_weights(self.asset, node, a, times) for node, _, _ in plan.meshes], axis=1
            )
            for row, f in enumerate(frames):
                skel_anim.GetBlendShapeWeightsAttr().Set(vt_array("Float", weights[row]), float(codes[f]))

    def _check_half_scales(self, scales: np.ndarray, where) -> None:
        error = np.abs(scales.astype(np.float16).astype(np.float64) - scales) / np.maximum(np.abs(scales), 1e-12)
        if error.size and error.max() > HALF_SCALE_TOLERANCE:
            self.warnings.append(
                f"{where}: joint scales rounded to half precision (relative error up to {error.max():.2g})"
            )
