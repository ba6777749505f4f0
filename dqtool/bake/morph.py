"""Bake skinned animation into glTF morph targets, so any viewer shows a method it does not implement.

Two modes, each a plain function over the Asset with its options in :class:`BakeOptions`:

- ``full``: each skinned mesh becomes a static mesh on a new root node; one morph target per frame holds the posed
  world-space positions (and normals) as deltas from the bind-pose mesh, and a ``weights`` animation selects it.
- ``corrective``: the skin, skeleton and original animation stay; each frame's target holds bind-space deltas chosen
  so that the viewer's own linear skinning of ``base + delta`` gives the chosen method's pose at that frame.

Corrective deltas invert each vertex's blended linear-skinning matrix ``A = sum_k w_k M_k``
(:mod:`dqtool.bake.corrective`).  Where ``A``'s 3x3 part is singular or ill-conditioned (``|det A| < 1e-9 * (|A|_F /
sqrt 3)^3``), the fallback is the least-squares solution through the pseudo-inverse; those vertex-frames are counted
in ``BakeSummary.fallback_vertex_frames``.  Deltas of vertices driven by one bone are exactly zero (linear and dual
quaternion skinning agree there), and deltas below ``1e-7`` of the model size are set to zero, so sparse storage
pays off.
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..animation import model_size
from ..errors import InputError, UsageError
from ..model import Animation, Asset, Channel, Instance, Primitive, TargetSelection
from ..posed import with_static_meshes
from ..skinning import accel
from ..skinning.pipeline import PosedPrimitive, limb_axis_notes, skinned_primitives
from .corrective import corrective_deltas
from .sampling import BATCH_VERTEX_FRAMES, BakeOptions, clip_name, clip_times, posed_batches, uses_kernels

if TYPE_CHECKING:  # imported where used: a point cache bake needs no glTF module
    from ..io.gltf.targets import FrameStats, TargetEncoding, TargetSpool

MODES = ("full", "corrective")
BAKED_INTERPOLATION = {"step": "STEP", "linear": "LINEAR"}
"""The glTF sampler interpolation of the baked weight keys, per ``--interpolation`` choice (the glTF names are
:data:`dqtool.model.INTERPOLATIONS`)."""


@dataclass
class BakeSummary:
    """What a bake did: frames per animation, targets written, fallback count, the limb axis the method used."""

    frames: dict[str, int] = field(default_factory=dict)
    targets: int = 0
    vertices: int = 0
    fallback_vertex_frames: int = 0
    zero_delta_share: float = 0.0
    warnings: list[str] = field(default_factory=list)
    limb_axis: str = ""

    def note_limb_axis(self, posed: list[PosedPrimitive]) -> None:
        """Record the limb axis of the first batch (every batch of a primitive uses the same)."""
        if not self.limb_axis:
            self.limb_axis, warnings = limb_axis_notes(posed)
            self.warnings += warnings


@dataclass
class _Track:
    """One skinned primitive's baked frames: ``positions``/``normals`` ``(F_total, N, 3)`` float32 deltas held in
    memory, or (``spool``) encoded into a temporary file batch by batch, so the clip is never held at once."""

    instance: Instance
    primitive_index: int
    vertices: int
    positions: np.ndarray | None = None
    normals: np.ndarray | None = None
    spool: TargetSpool | None = None
    has_normals: bool = False
    source_path: str | None = None

    def store(
        self, frames: slice, positions: np.ndarray, normals: np.ndarray | None, stats: dict | None = None
    ) -> None:
        """Keep frames ``frames`` (of the whole bake): ``(f, N, 3)`` deltas, normals None when not computed, and
        what is known of them already (``stats``: attribute -> :class:`~dqtool.io.gltf.targets.FrameStats`)."""
        if self.spool is None:
            self.positions[frames] = positions
            if self.normals is not None and normals is not None:
                self.normals[frames] = normals
            return
        batch = {"POSITION": positions.astype(np.float32, copy=False)}
        if self.has_normals:
            batch["NORMAL"] = np.zeros_like(batch["POSITION"]) if normals is None else normals.astype(np.float32)
        try:
            self.spool.append(batch, stats)
        except ValueError as error:  # a non-finite delta: the same refusal as a save of targets held in memory
            raise InputError(f"{error} (computed from this input); nothing written", self.source_path) from error

    def nonzero_positions(self) -> int:
        if self.spool is not None:
            return self.spool.nonzero_positions
        return int(np.count_nonzero(np.any(self.positions != 0, axis=-1)))

    def targets(self) -> list[dict[str, np.ndarray]] | TargetSpool:
        """What the baked primitive's ``targets`` become: one dict per frame, or the spool standing for them."""
        if self.spool is not None:
            return self.spool
        targets = []
        for k in range(self.positions.shape[0]):
            target = {"POSITION": self.positions[k]}
            if self.normals is not None:
                target["NORMAL"] = self.normals[k]
            targets.append(target)
        return targets


def bake(asset: Asset, options: BakeOptions, progress: Callable | None = None, encoding: TargetEncoding | None = None):
    """Bake ``asset`` as ``options`` say; returns ``(baked Asset, BakeSummary)``. The input is not modified.

    Args:
        progress: optional progress-bar factory, see :func:`dqtool.bake.sampling.posed_batches`.
        encoding: encode the targets into temporary files as each batch is computed (the baked primitives'
            ``targets`` are then :class:`~dqtool.io.gltf.targets.TargetSpool` s, which only
            :func:`dqtool.io.gltf.write_gltf` writes: see :func:`spooled_bake`); None: hold them in memory.

    Raises:
        UsageError: unknown mode or interpolation, or no skinned mesh.
        InputError: a delta came out NaN or infinite (spooled targets; held ones are refused when saved).
    """
    if options.mode not in MODES:
        raise UsageError(f"unknown bake mode {options.mode!r} (use {' or '.join(MODES)})")
    if options.interpolation not in BAKED_INTERPOLATION:
        raise UsageError(f"unknown interpolation {options.interpolation!r} (use step or linear)")
    clips = clip_times(asset, options)
    total = sum(len(t) for _, t in clips)
    tracks = _empty_tracks(asset, total, encoding)
    summary = BakeSummary(targets=total, vertices=sum(t.vertices for t in tracks))
    try:
        _bake_clips(asset, options, clips, tracks, summary, progress)
    except BaseException:  # a refusal or an interruption: the spools go now, not when collected
        for track in tracks:
            if track.spool is not None:
                track.spool.close()
        raise
    nonzero = sum(t.nonzero_positions() for t in tracks)
    summary.zero_delta_share = 1.0 - nonzero / max(total * summary.vertices, 1)
    build = _build_full if options.mode == "full" else _build_corrective
    return build(asset, tracks, clips, options, total, encoding), summary


def _bake_clips(asset: Asset, options: BakeOptions, clips, tracks: list[_Track], summary: BakeSummary, progress):
    """Pose every clip batch by batch and store each batch's deltas in the tracks."""
    size = model_size(asset)
    compiled = all(uses_kernels(asset, len(times), options.mode) for _, times in clips)
    offset = 0
    for animation_index, times in clips:
        summary.frames[clip_name(asset, animation_index)] = len(times)
        for frames, posed in posed_batches(asset, options, animation_index, times, progress):
            summary.note_limb_axis(posed)
            frames = slice(offset + frames.start, offset + frames.stop)
            summary.fallback_vertex_frames += _store_batch(asset, options.mode, posed, tracks, frames, size, compiled)
        offset += len(times)


@contextlib.contextmanager
def spooled_bake(
    asset: Asset,
    options: BakeOptions,
    output: str | Path,
    *,
    quantize: bool = False,
    sparse: bool = True,
    progress: Callable | None = None,
) -> Iterator[tuple[Asset, BakeSummary]]:
    """:func:`bake` for a glTF ``output``, its targets encoded (as ``write_gltf`` would with ``quantize_targets``
    and ``sparse``) into temporary files beside it as each batch is computed; yields ``(baked Asset, summary)`` to
    write with :func:`dqtool.io.files.save` (the same options), and closes the temporary files after.  Another
    format's ``output`` gets a plain :func:`bake`."""
    from ..io.gltf.targets import TargetEncoding, TargetSpool

    folder = Path(output).absolute().parent
    if not folder.is_dir():
        raise UsageError("the output folder does not exist", str(output))
    if Path(output).suffix.lower() not in (".glb", ".gltf"):  # another format's writer reads targets held in memory
        yield bake(asset, options, progress)
        return
    baked, summary = bake(asset, options, progress, TargetEncoding(folder, quantize=quantize, sparse=sparse))
    try:
        yield baked, summary
    finally:
        for mesh in baked.meshes:
            for primitive in mesh.primitives:
                if isinstance(primitive.targets, TargetSpool):
                    primitive.targets.close()


def _key_times(times: np.ndarray) -> np.ndarray:
    """``(F,)`` float32 key times, each the largest float32 not after its frame time.

    glTF stores key times as float32; rounding up would make a viewer sampling at frame k's exact time show frame
    k - 1 under STEP interpolation.
    """
    keys = times.astype(np.float32)
    late = keys.astype(np.float64) > times
    keys[late] = np.nextafter(keys[late], np.float32(-np.inf))
    return keys


def _empty_tracks(asset: Asset, frames: int, encoding: TargetEncoding | None) -> list[_Track]:
    tracks = []
    for instance, p, primitive in skinned_primitives(asset):
        n, has_normals = primitive.vertex_count, primitive.normals is not None
        track = _Track(instance, p, n, has_normals=has_normals, source_path=asset.source_path)
        if encoding is not None:
            track.spool = encoding.spool(_label(asset, instance.mesh, p))
        else:
            track.positions = np.zeros((frames, n, 3), np.float32)
            track.normals = np.zeros((frames, n, 3), np.float32) if has_normals else None
        tracks.append(track)
    if not tracks:
        raise UsageError("the asset has no skinned mesh to bake", asset.source_path)
    return tracks


def _label(asset: Asset, mesh: int, primitive: int) -> str:
    return f"mesh {mesh} {asset.meshes[mesh].name!r} primitive {primitive}"


def _store_batch(
    asset, mode: str, posed: list[PosedPrimitive], tracks, frames: slice, size: float, compiled: bool = False
) -> int:
    """Write one batch of posed frames into the tracks as deltas; returns the fallback vertex-frame count."""
    fallbacks = 0
    for track, item in zip(tracks, posed):
        primitive = asset.meshes[track.instance.mesh].primitives[track.primitive_index]
        fused = compiled and track.spool is not None and primitive.vertex_count > 0
        if mode == "full":
            pairs = [(item.deformed.positions, primitive.positions)]
            if track.has_normals:
                pairs.append((item.deformed.normals, primitive.normals))
        else:
            positions, normals, count = corrective_deltas(primitive, item, size, compiled)
            fallbacks += count
            pairs = [(positions, None)] + ([(normals, None)] if normals is not None else [])
        if fused:  # the deltas, their float32 cast and what the encoding needs of them in one compiled pass
            done = [_compiled_deltas(values, base) for values, base in pairs]
            stats = dict(zip(("POSITION", "NORMAL"), (s for _, s in done)))
            track.store(frames, done[0][0], done[1][0] if len(done) > 1 else None, stats)
            continue
        deltas = [values if base is None else values - np.asarray(base, np.float64) for values, base in pairs]
        track.store(frames, deltas[0], deltas[1] if len(deltas) > 1 else None)
    return fallbacks


def _compiled_deltas(values: np.ndarray, base: np.ndarray | None) -> tuple[np.ndarray, FrameStats]:
    """``(F, N, 3)`` float32 ``values - base`` (``values`` when ``base`` is None) and their FrameStats, from one
    pass of :func:`dqtool.skinning.kernels.delta_kernel` (the same values as numpy's, bit for bit)."""
    from ..io.gltf.targets import FrameStats

    kernels = accel.kernels()
    frames, n = values.shape[:2]
    blocks = -(-n // kernels.BLOCK)
    out = np.empty((frames, n, 3), np.float32)
    nonzero = np.empty((frames, n), bool)
    lows, highs = np.empty((frames, blocks, 3), np.float32), np.empty((frames, blocks, 3), np.float32)
    finite = np.empty((frames, blocks), bool)
    base = np.zeros((0, 3)) if base is None else np.ascontiguousarray(base, dtype=np.float64)
    kernels.run(kernels.delta_kernel, n, np.ascontiguousarray(values), base, out, nonzero, lows, highs, finite)
    return out, FrameStats(nonzero, lows.min(axis=1), highs.max(axis=1), finite.all(axis=1))


def _weights_animation(node: int, times: np.ndarray, first: int, total: int, interpolation: str) -> Channel:
    """The channel whose key k shows target ``first + k`` of ``total`` alone; its values are a TargetSelection,
    not the ``(F, total)`` array (a bake of every frame of a long clip would hold F x F numbers)."""
    return Channel(
        node=node,
        path="weights",
        times=_key_times(times).astype(np.float64),
        values=TargetSelection(first, len(times), total),
        interpolation=interpolation,
    )


def _animations_for(clips, options, node_of_track, total) -> list[tuple[int | None, list[Channel]]]:
    """Per baked clip, the weights channels that select its frames on each baked node."""
    interpolation = BAKED_INTERPOLATION[options.interpolation]
    result, first = [], 0
    for animation_index, times in clips:
        channels = [_weights_animation(node, times, first, total, interpolation) for node in node_of_track]
        result.append((animation_index, channels))
        first += len(times)
    return result


def _build_full(asset: Asset, tracks: list[_Track], clips, options: BakeOptions, total: int, _encoding=None) -> Asset:
    def baked_copy(track: _Track, primitive: Primitive) -> Primitive:
        primitive.tangents = None  # posed tangents are not baked; a viewer derives them
        primitive.targets = track.targets()
        return primitive

    out, new_nodes = with_static_meshes(asset, tracks, baked_copy, "baked")
    for node in new_nodes.values():
        mesh = out.meshes[next(i.mesh for i in out.instances if i.node == node)]
        mesh.weights, mesh.target_names = np.zeros(total), _frame_names(asset, clips)
    out.animations = _merged_animations(
        asset, _animations_for(clips, options, list(new_nodes.values()), total), replaced_nodes=set(new_nodes)
    )
    return out


def _build_corrective(
    asset: Asset, tracks: list[_Track], clips, options: BakeOptions, total: int, encoding: TargetEncoding | None
) -> Asset:
    out = copy.deepcopy(asset)
    nodes, seen_meshes = [], set()
    instance_of = {(i.node, i.mesh): i for i in out.instances}  # keyed before a shared mesh gets its own copy
    for track in tracks:
        instance = instance_of[(track.instance.node, track.instance.mesh)]
        if instance.node not in nodes:
            if instance.mesh in seen_meshes:  # a mesh shared by two skinned nodes needs its own copy
                out.meshes.append(copy.deepcopy(out.meshes[instance.mesh]))
                instance.mesh = len(out.meshes) - 1
            seen_meshes.add(instance.mesh)
            nodes.append(instance.node)
            mesh = out.meshes[instance.mesh]
            mesh.weights = np.zeros(total)
            mesh.target_names = _frame_names(asset, clips)
        out.meshes[instance.mesh].primitives[track.primitive_index].targets = track.targets()
    for mesh_index in {i.mesh for i in out.instances if i.node in nodes}:
        for p, primitive in enumerate(out.meshes[mesh_index].primitives):  # unskinned ones still need targets
            if len(primitive.targets) != total:
                primitive.targets = _zero_targets(primitive, total, encoding, _label(out, mesh_index, p))
    out.animations = _merged_animations(asset, _animations_for(clips, options, nodes, total), replaced_nodes=set(nodes))
    return out


def _zero_targets(primitive: Primitive, total: int, encoding: TargetEncoding | None, label: str):
    """``total`` all-zero POSITION targets for ``primitive``, held or (``encoding``) spooled a few at a time."""
    if encoding is None:
        return [{"POSITION": np.zeros_like(primitive.positions)} for _ in range(total)]
    spool = encoding.spool(label)
    step = max(1, BATCH_VERTEX_FRAMES // max(primitive.vertex_count, 1))
    for start in range(0, total, step):
        spool.append({"POSITION": np.zeros((min(step, total - start), primitive.vertex_count, 3), np.float32)})
    return spool


def _merged_animations(asset, weight_channels, replaced_nodes: set[int]) -> list[Animation]:
    """The baked clips: each source clip's channels, less the morph weights of baked nodes, plus the new ones."""
    animations = []
    for animation_index, channels in weight_channels:
        if animation_index is None:
            animations.append(Animation(name="rest", channels=channels))
            continue
        source = asset.animations[animation_index]
        # shallow copies: the key arrays are only read from here on (a clip of 2**24 keys is not copied again)
        kept = [copy.copy(c) for c in source.channels if not (c.path == "weights" and c.node in replaced_nodes)]
        animations.append(Animation(name=source.name, channels=kept + channels, extras=copy.deepcopy(source.extras)))
    return animations


def _frame_names(asset: Asset, clips) -> list[str]:
    names = []
    for animation_index, times in clips:
        label = "rest" if animation_index is None else (asset.animations[animation_index].name or str(animation_index))
        names += [f"{label}_{k:04d}" for k in range(len(times))]
    return names
