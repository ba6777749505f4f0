"""Morph target encoding: one target's accessors as the writer stores them, and targets spooled to disk.

:func:`add_target` turns one morph target (``{"POSITION": (N, 3) delta, ...}``) into accessors of a
:class:`~dqtool.io.gltf.accessors.BufferBuilder`: float32 or (``quantize``) normalized int16, dense or (``sparse``)
sparse where smaller, ``min``/``max`` on POSITION.  :func:`dqtool.io.gltf.write_gltf` calls it for targets held in
memory; a bake calls it through :class:`TargetSpool` as each batch of frames is computed, so the encoded bytes go to
a temporary file beside the output at once and the clip is never held in memory.  The writer then takes the spool's
accessors and copies its bytes into the output in the same place and order as targets held in memory would take,
so both ways give the same file byte for byte.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .accessors import (
    ARRAY_BUFFER,
    SHORT,
    BufferBuilder,
    FileSegment,
    encode_sparse_if_smaller,
    nonzero_rows,
    quantize_normalized,
)

QUANTIZABLE_TARGETS = frozenset({"POSITION", "NORMAL", "TANGENT"})


@dataclass
class FrameStats:
    """What encoding F frames of one attribute needs to know of their float32 values, when their producer computed
    it with them (a bake's compiled pass) rather than in a pass of its own.

    Attributes:
        nonzero: ``(F, N)`` bool, the vertices with a non-zero delta.
        low, high: ``(F, C)`` per-column minimum and maximum.
        finite: ``(F,)`` bool, every value of the frame finite.
    """

    nonzero: np.ndarray
    low: np.ndarray
    high: np.ndarray
    finite: np.ndarray


def add_target(
    builder: BufferBuilder,
    target: dict[str, np.ndarray],
    *,
    quantize: bool,
    sparse: bool,
    known: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
) -> tuple[dict[str, int], bool]:
    """Add one morph target's accessors to ``builder``.

    Args:
        target: attribute name -> ``(N, C)`` delta (any float dtype; stored as float32).
        quantize: store deltas of POSITION, NORMAL or TANGENT whose values all lie in [-1, 1] as normalized int16.
        sparse: store a delta as a sparse accessor where that is smaller (:func:`encode_sparse_if_smaller`).
        known: attribute name -> ``(nonzero (N,), low (C,) or None, high (C,) or None)`` of its float32 values,
            already computed (unused for a delta that gets quantized; extremes at a zero are computed again, as
            the sign of a zero minimum depends on the order of the reduction).

    Returns:
        ``(attribute name -> accessor index, whether any delta was quantized)``.
    """
    out, quantized = {}, False
    for name, delta in target.items():
        values = np.ascontiguousarray(delta, dtype=np.float32)
        normalized = quantize and name in QUANTIZABLE_TARGETS and bool(np.all(np.abs(values) <= 1))
        nonzero, extremes = None, None
        if normalized:
            values = quantize_normalized(values, SHORT)
            quantized = True
        elif known and name in known:
            nonzero, low, high = known[name]
            if low is not None and high is not None and np.all(low != 0) and np.all(high != 0):
                extremes = (low, high)
        encoding = encode_sparse_if_smaller(values, nonzero=nonzero) if sparse else None
        out[name] = builder.add_accessor(
            values,
            target=ARRAY_BUFFER,
            normalized=normalized,
            min_max=name == "POSITION",
            sparse=encoding,
            extremes=extremes,
        )
    return out, quantized


@dataclass(frozen=True)
class TargetEncoding:
    """How spooled targets are encoded (the writer's ``quantize_targets`` and ``sparse``) and where they spool.

    Attributes:
        folder: the folder of the temporary files (the output's, so the final copy stays on one file system).
    """

    folder: Path
    quantize: bool = False
    sparse: bool = True

    def spool(self, label: str) -> TargetSpool:
        return TargetSpool(self, label)


class _FileBuilder(BufferBuilder):
    """A BufferBuilder whose bytes go to a file as they come instead of staying in memory."""

    def __init__(self, file) -> None:
        super().__init__()
        self.file = file

    def _store(self, data, padding: bytes) -> None:
        self.file.write(data)
        if padding:
            self.file.write(padding)


class TargetSpool:
    """One primitive's morph targets, encoded frame by frame into an anonymous temporary file.

    Stands in for ``Primitive.targets`` (a list of dicts) until the primitive is written: ``len()`` is the target
    count, and :func:`dqtool.io.gltf.write_gltf` places its accessors and copies its bytes.  The file has no name
    and goes with the process, whatever way it ends.

    Attributes:
        label: what the targets belong to, for error messages (``mesh 0 'body' primitive 0``).
        nonzero_positions: vertex-frames whose POSITION delta is not zero, over all frames appended.
    """

    def __init__(self, encoding: TargetEncoding, label: str) -> None:
        self.encoding, self.label = encoding, label
        self.file = tempfile.TemporaryFile(dir=encoding.folder, prefix=".dqtool-targets-")
        self.builder = _FileBuilder(self.file)
        self.targets: list[dict[str, int]] = []
        self.quantized = False
        self.nonzero_positions = 0

    def __len__(self) -> int:
        return len(self.targets)

    def append(self, frames: dict[str, np.ndarray], stats: dict[str, FrameStats] | None = None) -> None:
        """Encode ``frames``: attribute name -> ``(F, N, C)`` deltas, one target per frame (F of them), with what is
        known of them already (``stats``: attribute name -> :class:`FrameStats`).

        Raises:
            ValueError: a delta holds NaN or infinity (naming the target).
        """
        stats = stats or {}
        for k in range(len(next(iter(frames.values())))):
            target = {name: values[k] for name, values in frames.items()}
            known = {name: self._known(name, values, stats.get(name), k) for name, values in target.items()}
            if "POSITION" in target:
                self.nonzero_positions += int(np.count_nonzero(known["POSITION"][0]))
            indices, quantized = add_target(
                self.builder, target, quantize=self.encoding.quantize, sparse=self.encoding.sparse, known=known
            )
            self.targets.append(indices)
            self.quantized |= quantized

    def _known(self, name: str, values: np.ndarray, stats: FrameStats | None, k: int):
        """``(nonzero rows, low, high)`` of frame ``k``'s ``values`` (the extremes None when not computed yet),
        after checking they are finite."""
        finite = stats.finite[k] if stats is not None else np.isfinite(np.sum(values, dtype=np.float64))
        if not finite:
            raise ValueError(f"{self.label} target {len(self.targets)} {name} holds NaN or infinity")
        if stats is not None:
            return stats.nonzero[k], stats.low[k], stats.high[k]
        if name != "POSITION" and not self.encoding.sparse:
            return None, None, None
        return nonzero_rows(np.asarray(values).reshape(len(values), -1)), None, None

    def add_to(self, builder: BufferBuilder) -> list[dict[str, int]]:
        """Place the spooled targets in ``builder``; returns each target's attribute -> accessor index there."""
        self.file.flush()
        base = builder.add_spooled(self.builder, FileSegment(self.file, 0, self.builder.size))
        return [{name: base + index for name, index in target.items()} for target in self.targets]

    def close(self) -> None:
        self.file.close()
