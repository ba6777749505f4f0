"""glTF accessors <-> numpy arrays: decoding (strides, sparse, normalized integers) and the binary buffer builder.

Reading: :func:`read_accessor` turns accessor ``index`` of a document (a plain JSON dict) into an ``(count, C)``
array, checking every byte range against its bufferView and buffer.  Writing: :class:`BufferBuilder` packs arrays
into one buffer (4-byte aligned bufferViews, one per accessor) and returns the accessor and bufferView dicts.
:func:`encode_sparse_if_smaller` decides whether an array (a morph target delta, typically) is cheaper as a sparse
accessor.
"""

from __future__ import annotations

import errno
import os
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, BinaryIO

import numpy as np

from dqtool.errors import InputError
from dqtool.io import memory

BYTE, UNSIGNED_BYTE, SHORT, UNSIGNED_SHORT, UNSIGNED_INT, FLOAT = 5120, 5121, 5122, 5123, 5125, 5126
COMPONENT_DTYPES: MappingProxyType[int, np.dtype] = MappingProxyType(
    {
        BYTE: np.dtype("<i1"),
        UNSIGNED_BYTE: np.dtype("<u1"),
        SHORT: np.dtype("<i2"),
        UNSIGNED_SHORT: np.dtype("<u2"),
        UNSIGNED_INT: np.dtype("<u4"),
        FLOAT: np.dtype("<f4"),
    }
)
TYPE_COMPONENTS = MappingProxyType({"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16})
MATRIX_COLUMNS = MappingProxyType({"MAT2": 2, "MAT3": 3, "MAT4": 4})
COMPONENTS_TYPE = MappingProxyType({1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 9: "MAT3", 16: "MAT4"})
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
SPARSE_INDEX_TYPES = (UNSIGNED_BYTE, UNSIGNED_SHORT, UNSIGNED_INT)
MAX_STRIDE = 252
"""The largest byteStride glTF 2.0 allows."""
DECODED_BYTES_PER_COMPONENT = 16
"""What one decoded component costs the reader, for the memory ceiling: the decoded array, the copy the reader hands
out and the float64 array the model makes of it (an accessor with no bufferView costs no bytes in the file, so this
estimate is the only gate before allocating it)."""
# Largest magnitude of each integer component type, for normalized decoding (glTF 2.0 section 3.11).
NORMALIZED_DIVISOR = MappingProxyType({BYTE: 127.0, UNSIGNED_BYTE: 255.0, SHORT: 32767.0, UNSIGNED_SHORT: 65535.0})


# ---------------------------------------------------------------------------------------------------- reading


def read_accessor(
    doc: dict[str, Any], buffers: list[bytes], index: int, path: str | Path | None, budget: memory.Budget | None = None
) -> np.ndarray:
    """Decode one accessor.

    Args:
        doc: the glTF JSON document as a dict.
        buffers: the bytes of each ``doc["buffers"]`` entry.
        index: accessor index.
        path: the file, for error messages.
        budget: what the read may still allocate (default: the memory ceiling, for this accessor alone); the
            decoded size is charged to it before anything is allocated.

    Returns:
        ``(count, C)`` array, C = component count of the accessor type (16 for MAT4, column-major as stored).
        Normalized integer accessors come back as float32 in [0, 1] or [-1, 1]; other accessors keep their
        component dtype (float32, uint8 ... uint32) in native byte order.

    Raises:
        InputError: a missing or malformed accessor, a byte range outside its bufferView or buffer, or more
            memory than the ceiling.
    """
    accessor = _element(doc, "accessors", index, "accessor", path)
    where = f"accessor {index}"
    component_type = accessor.get("componentType")
    if not _is_int(component_type) or component_type not in COMPONENT_DTYPES:
        raise InputError(f"{where}: unknown componentType {component_type!r}", _str(path))
    if not isinstance(accessor.get("type"), str) or accessor["type"] not in TYPE_COMPONENTS:
        raise InputError(f"{where}: unknown type {accessor.get('type')!r}", _str(path))
    count = _natural(accessor, "count", None, where, path)
    components = TYPE_COMPONENTS[accessor["type"]]
    dtype = COMPONENT_DTYPES[component_type]
    budget = budget or memory.Budget(_str(path))

    def charge() -> None:
        budget.charge(
            float(count) * components * DECODED_BYTES_PER_COMPONENT,
            lambda: f"{where}: decoding {count} {accessor['type']} elements",
        )

    if accessor.get("bufferView") is None:
        charge()  # nothing in the file backs it: the estimate is the only gate
        values = np.zeros((count, components), dtype=dtype.newbyteorder("="))
    else:
        view_bytes, stride_given = _view_bytes(doc, buffers, accessor["bufferView"], where, path)
        offset = _natural(accessor, "byteOffset", 0, where, path)
        values = _strided_elements(view_bytes, offset, stride_given, count, accessor["type"], dtype, where, path)
        charge()  # the elements fit in their bufferView, but many accessors may decode the same bytes
    if accessor.get("sparse") is not None:
        _apply_sparse(doc, buffers, accessor, values, where, path)
    if accessor.get("normalized"):
        return dequantize(values, component_type)
    return values


def dequantize(values: np.ndarray, component_type: int) -> np.ndarray:
    """Normalized integers -> float32 per glTF 2.0: signed ``max(c / (2^(b-1) - 1), -1)``, unsigned ``c / (2^b - 1)``.

    Args:
        values: integer array of any shape, stored as ``component_type``.
        component_type: 5120, 5121, 5122 or 5123 (5126 returns the values as float32 unchanged).

    Returns:
        float32 array of the same shape.
    """
    if component_type == FLOAT:
        return np.asarray(values, dtype=np.float32)
    if component_type not in NORMALIZED_DIVISOR:
        raise ValueError(f"componentType {component_type} cannot be normalized")
    decoded = np.asarray(values, dtype=np.float64) / NORMALIZED_DIVISOR[component_type]
    return np.maximum(decoded, -1.0).astype(np.float32)


def _element(doc: dict[str, Any], key: str, index: Any, label: str, path: str | Path | None) -> dict[str, Any]:
    items = doc.get(key, [])
    if not isinstance(items, list) or not _is_int(index) or not 0 <= index < len(items):
        raise InputError(f"{label} {index!r} does not exist (the file has {len(items)})", _str(path))
    if not isinstance(items[index], dict):
        raise InputError(f"{label} {index} is not an object", _str(path))
    return items[index]


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _natural(obj: dict[str, Any], key: str, default: int | None, where: str, path: str | Path | None) -> int:
    """``obj[key]`` (or ``default`` when absent), which must be an integer >= 0."""
    value = obj.get(key, default)
    if not _is_int(value) or value < 0:
        raise InputError(f"{where}: invalid {key} {value!r} (must be an integer >= 0)", _str(path))
    return value


def read_view_bytes(
    doc: dict[str, Any], buffers: list[bytes], view_index: int, where: str, path: str | Path | None
) -> memoryview:
    """The bytes of bufferView ``view_index``, checked against its buffer (``where`` starts a refusal's message)."""
    return _view_bytes(doc, buffers, view_index, where, path)[0]


def _view_bytes(
    doc: dict[str, Any], buffers: list[bytes], view_index: int, where: str, path: str | Path | None
) -> tuple[memoryview, int | None]:
    """The bytes of a bufferView (checked against its buffer) and its byteStride."""
    view = _element(doc, "bufferViews", view_index, f"{where}: bufferView", path)
    buffer_index = view.get("buffer")
    if not isinstance(buffer_index, int) or not 0 <= buffer_index < len(buffers):
        raise InputError(f"{where}: bufferView {view_index} names missing buffer {buffer_index!r}", _str(path))
    start = _natural(view, "byteOffset", 0, f"{where}: bufferView {view_index}", path)
    length = _natural(view, "byteLength", None, f"{where}: bufferView {view_index}", path)
    stride = view.get("byteStride")
    if stride is not None and (not _is_int(stride) or not 4 <= stride <= MAX_STRIDE):
        raise InputError(
            f"{where}: bufferView {view_index} has an invalid byteStride {stride!r} (must be 4..{MAX_STRIDE})",
            _str(path),
        )
    return byte_range(buffers, buffer_index, start, length, f"{where}: bufferView {view_index}", path), stride


def byte_range(
    buffers: list[bytes], buffer: int, start: int, length: int, where: str, path: str | Path | None
) -> memoryview:
    """Bytes ``start .. start + length`` of ``buffers[buffer]``, refused (``where`` starts the message) when they
    run past its end."""
    data = buffers[buffer]
    if start + length > len(data):
        raise InputError(
            f"{where} spans bytes {start}..{start + length} but buffer {buffer} holds {len(data)} bytes", _str(path)
        )
    return memoryview(data)[start : start + length]


def _element_layout(accessor_type: str, dtype: np.dtype) -> tuple[int, int, int]:
    """(columns, rows per column, padded column size in bytes) of one element.

    Matrix columns are padded to 4 bytes (MAT2 of bytes, MAT3 of bytes or shorts); vectors are one column.
    """
    columns = MATRIX_COLUMNS.get(accessor_type, 1)
    rows = TYPE_COMPONENTS[accessor_type] // columns
    column_bytes = rows * dtype.itemsize
    if columns > 1:
        column_bytes += -column_bytes % 4
    return columns, rows, column_bytes


def _strided_elements(
    view: memoryview,
    offset: int,
    stride: int | None,
    count: int,
    accessor_type: str,
    dtype: np.dtype,
    where: str,
    path: str | Path | None,
) -> np.ndarray:
    """``(count, C)`` copy of the elements of an accessor inside its bufferView bytes."""
    columns, rows, column_bytes = _element_layout(accessor_type, dtype)
    element_bytes = columns * column_bytes
    stride = int(stride) if stride else element_bytes
    if stride < element_bytes:
        raise InputError(
            f"{where}: byteStride {stride} is smaller than one element ({element_bytes} bytes)", _str(path)
        )
    if count == 0:
        return np.zeros((0, columns * rows), dtype=dtype.newbyteorder("="))
    end = offset + stride * (count - 1) + element_bytes
    if offset < 0 or end > len(view):
        raise InputError(
            f"{where}: needs bytes {offset}..{end} of its bufferView but the bufferView has {len(view)} bytes",
            _str(path),
        )
    raw = np.frombuffer(view, dtype=np.uint8, count=end - offset, offset=offset)
    padded = np.zeros(stride * count, dtype=np.uint8)
    padded[: len(raw)] = raw
    elements = padded.reshape(count, stride)[:, :element_bytes].reshape(count, columns, column_bytes)
    values = np.ascontiguousarray(elements[:, :, : rows * dtype.itemsize]).view(dtype)
    return values.reshape(count, columns * rows).astype(dtype.newbyteorder("="))


def _apply_sparse(
    doc: dict[str, Any],
    buffers: list[bytes],
    accessor: dict[str, Any],
    values: np.ndarray,
    where: str,
    path: str | Path | None,
) -> None:
    """Overwrite the rows of ``values`` ``(count, C)`` that the accessor's sparse section substitutes (in place)."""
    sparse = accessor["sparse"]
    if not isinstance(sparse, dict):
        raise InputError(f"{where}: sparse is not an object", _str(path))
    count = _natural(sparse, "count", None, f"{where} sparse", path)
    indices_info, values_info = sparse.get("indices"), sparse.get("values")
    if not isinstance(indices_info, dict) or not isinstance(values_info, dict):
        raise InputError(f"{where}: sparse indices and values must be objects", _str(path))
    index_type = indices_info.get("componentType")
    if index_type not in SPARSE_INDEX_TYPES:
        raise InputError(f"{where}: sparse indices have invalid componentType {index_type!r}", _str(path))
    indices = _sparse_part(
        doc, buffers, indices_info, count, "SCALAR", COMPONENT_DTYPES[index_type], f"{where} sparse indices", path
    )[:, 0].astype(np.int64)
    substitutes = _sparse_part(
        doc,
        buffers,
        values_info,
        count,
        accessor["type"],
        COMPONENT_DTYPES[accessor["componentType"]],
        f"{where} sparse values",
        path,
    )
    if count and (indices.min() < 0 or indices.max() >= len(values)):
        raise InputError(
            f"{where}: sparse index {int(indices.max())} out of range for {len(values)} elements", _str(path)
        )
    values[indices] = substitutes


def _sparse_part(
    doc: dict[str, Any],
    buffers: list[bytes],
    info: dict[str, Any],
    count: int,
    accessor_type: str,
    dtype: np.dtype,
    where: str,
    path: str | Path | None,
) -> np.ndarray:
    """The ``count`` tightly packed elements of a sparse section's ``indices`` or ``values``."""
    view, _ = _view_bytes(doc, buffers, info.get("bufferView"), where, path)
    offset = _natural(info, "byteOffset", 0, where, path)
    return _strided_elements(view, offset, None, count, accessor_type, dtype, where, path)


def _str(path: str | Path | None) -> str | None:
    return None if path is None else str(path)


# ---------------------------------------------------------------------------------------------------- writing


@dataclass
class SparseEncoding:
    """The rows of an array that differ from zero.

    Attributes:
        indices: ``(S,)`` uint8/uint16/uint32 row indices, increasing (the smallest type that holds them).
        values: ``(S, C)`` the rows themselves, same dtype as the array.
        count: row count of the full array.
    """

    indices: np.ndarray
    values: np.ndarray
    count: int


SPARSE_JSON_BYTES = 120
"""What a sparse accessor adds to the JSON (its ``sparse`` object, a second bufferView), counted against it."""


def encode_sparse_if_smaller(
    array: np.ndarray, value_itemsize: int | None = None, nonzero: np.ndarray | None = None
) -> SparseEncoding | None:
    """A sparse encoding of ``array`` (non-zero rows over an all-zero base) when it takes fewer bytes than dense.

    Morph target deltas are usually zero on most vertices; bake code can call this to see whether a target will be
    stored sparse, and :func:`dqtool.io.gltf.write_gltf` calls it for every morph target array and morph weights animation output (``sparse``).
    An all-zero array gives an encoding with ``S == 0``: the writer then stores an accessor with no data at all.

    Args:
        array: ``(N,)`` or ``(N, C)`` numeric array.
        value_itemsize: bytes per component as it will be stored (default: ``array.itemsize``).
        nonzero: ``(N,)`` bool, the rows with a non-zero value when already known (:func:`nonzero_rows`).

    Returns:
        :class:`SparseEncoding`, or None when the dense layout is as small or smaller.
    """
    rows = np.asarray(array)
    rows = rows.reshape(len(rows), -1)
    itemsize = value_itemsize or rows.itemsize
    nonzero = np.flatnonzero(nonzero_rows(rows) if nonzero is None else nonzero)
    if not sparse_is_smaller(len(rows), len(nonzero), rows.shape[1] * itemsize):
        return None
    return SparseEncoding(nonzero.astype(sparse_index_dtype(len(rows))), rows[nonzero], len(rows))


def sparse_index_dtype(count: int) -> type:
    """The smallest index type of a sparse accessor of ``count`` elements."""
    return np.uint8 if count <= 256 else np.uint16 if count <= 65536 else np.uint32


def sparse_is_smaller(count: int, nonzero: int, element_bytes: int) -> bool:
    """Whether ``nonzero`` of ``count`` elements of ``element_bytes`` each take fewer bytes sparse than dense,
    counting the JSON a sparse accessor adds (none when all are zero: an accessor with no data at all)."""
    json_bytes = SPARSE_JSON_BYTES if nonzero else 0
    index_bytes = np.dtype(sparse_index_dtype(count)).itemsize
    sparse_bytes = json_bytes + _padded(nonzero * index_bytes) + _padded(nonzero * element_bytes)
    return sparse_bytes < _padded(count * element_bytes)


def nonzero_rows(rows: np.ndarray) -> np.ndarray:
    """``(N, C)`` -> ``(N,)`` bool: rows with a non-zero value, one column at a time (numpy's ``any`` over an axis
    of 3 goes element by element, several times slower)."""
    found = rows[:, 0] != 0 if rows.shape[1] else np.zeros(len(rows), bool)
    for c in range(1, rows.shape[1]):
        found |= rows[:, c] != 0
    return found


def column_extremes(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(N, C)`` -> per-column minimum and maximum, reduced 16 rows at a time (numpy reduces an axis of length
    C < 16 row by row, about fifteen times slower)."""
    n, c = rows.shape
    head = n - n % 16
    lows, highs = [], []
    if head:
        wide = rows[:head].reshape(-1, 16 * c)
        lows.append(wide.min(axis=0).reshape(16, c).min(axis=0))
        highs.append(wide.max(axis=0).reshape(16, c).max(axis=0))
    if head < n:
        lows.append(rows[head:].min(axis=0))
        highs.append(rows[head:].max(axis=0))
    return np.minimum.reduce(lows), np.maximum.reduce(highs)


def quantize_normalized(array: np.ndarray, component_type: int) -> np.ndarray:
    """Float values in [-1, 1] (signed) or [0, 1] (unsigned) -> the nearest normalized integers.

    Args:
        array: float array of any shape.
        component_type: 5120, 5121, 5122 or 5123.

    Returns:
        integer array (the component type's dtype) of the same shape.
    """
    divisor = NORMALIZED_DIVISOR[component_type]
    dtype = COMPONENT_DTYPES[component_type]
    info = np.iinfo(dtype)
    scaled = np.rint(np.asarray(array, dtype=np.float64) * divisor)
    return np.clip(scaled, info.min, info.max).astype(dtype.newbyteorder("="))


def component_type_of(dtype: np.dtype) -> int:
    """glTF componentType of a numpy dtype (int8, uint8, int16, uint16, uint32, float32)."""
    for component_type, candidate in COMPONENT_DTYPES.items():
        if np.dtype(dtype).newbyteorder("<") == candidate:
            return component_type
    raise ValueError(f"no glTF component type for dtype {dtype}")


def _padded(size: int) -> int:
    return size + (-size % 4)


@dataclass
class FileSegment:
    """``length`` bytes of an open binary ``file`` from ``offset``: buffer contents spooled to disk."""

    file: BinaryIO
    offset: int
    length: int


class BufferBuilder:
    """Packs arrays into one binary buffer and collects the matching accessor and bufferView dicts.

    Every accessor gets its own bufferView, 4-byte aligned; vertex attributes whose element size is not a multiple
    of 4 get a ``byteStride`` (the only case a stride is written).  The buffer is a list of chunks, bytes held in
    memory or :class:`FileSegment` s of a spool (:meth:`add_spooled`); :meth:`write_to` streams it to a file
    without joining it.
    """

    def __init__(self) -> None:
        self.chunks: list[bytes | memoryview | FileSegment] = []
        self.size = 0
        self.buffer_views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []

    @classmethod
    def holding(cls, data: bytes) -> BufferBuilder:
        """A builder whose buffer is ``data`` (views and accessors already described elsewhere)."""
        builder = cls()
        builder.chunks, builder.size = [data], len(data)
        return builder

    def blob(self) -> bytes:
        """The whole buffer, in memory (spooled segments read back)."""
        return b"".join(_segment_bytes(c) if isinstance(c, FileSegment) else c for c in self.chunks)

    def write_to(self, out: BinaryIO) -> None:
        """Write the buffer to the binary file ``out`` at its current position: memory chunks as they are, spooled
        segments copied file to file by the kernel."""
        for chunk in self.chunks:
            if isinstance(chunk, FileSegment):
                out.flush()
                copy_segment(chunk, out)
            elif chunk:
                write_all(out, chunk)

    def add_view(self, data: bytes | memoryview, target: int | None = None, stride: int | None = None) -> int:
        """Append a bufferView holding ``data`` (padded to 4 bytes); returns its index."""
        view: dict[str, Any] = {"buffer": 0, "byteOffset": self.size, "byteLength": len(data)}
        if stride is not None:
            view["byteStride"] = stride
        if target is not None:
            view["target"] = target
        padding = b"\0" * (-len(data) % 4)
        self._store(data, padding)
        self.size += len(data) + len(padding)
        self.buffer_views.append(view)
        return len(self.buffer_views) - 1

    def _store(self, data: bytes | memoryview, padding: bytes) -> None:
        # a view of the array itself, not a copy: the writer's arrays are not changed before the buffer is written
        self.chunks += [data, padding]

    def add_spooled(self, spool: BufferBuilder, segment: FileSegment) -> int:
        """Append the views and accessors ``spool`` collected, whose bytes are ``segment`` (4-byte aligned, as
        this buffer is); returns the index the spool's first accessor gets here."""
        view_base, accessor_base = len(self.buffer_views), len(self.accessors)
        for view in spool.buffer_views:
            self.buffer_views.append(dict(view, byteOffset=view["byteOffset"] + self.size))
        for accessor in spool.accessors:
            self.accessors.append(_rebased(accessor, view_base))
        self.chunks.append(segment)
        self.size += segment.length
        return accessor_base

    def add_accessor(
        self,
        array: np.ndarray,
        *,
        target: int | None = None,
        normalized: bool = False,
        min_max: bool = False,
        sparse: SparseEncoding | None = None,
        accessor_type: str | None = None,
        extremes: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> int:
        """Append an accessor for ``array``; returns its index.

        Args:
            array: ``(N,)`` or ``(N, C)`` of a glTF component dtype (int8 ... uint32, float32); ``(N, 16)`` for MAT4
                with column-major rows.
            target: ARRAY_BUFFER for vertex attributes, ELEMENT_ARRAY_BUFFER for indices, None otherwise.
            normalized: the integers are normalized.
            min_max: write ``min`` and ``max`` (of the full array, as stored).
            sparse: store these rows over a zero base instead of ``array`` (from :func:`encode_sparse_if_smaller`).
            accessor_type: glTF type; default from the column count (1 SCALAR, 2..4 VECn, 9 MAT3, 16 MAT4).
            extremes: the per-column minimum and maximum for ``min_max`` when already known.
        """
        rows = np.asarray(array)
        rows = rows.reshape(len(rows), -1)
        component_type = component_type_of(rows.dtype)
        accessor: dict[str, Any] = {
            "componentType": component_type,
            "count": len(rows),
            "type": accessor_type or COMPONENTS_TYPE[rows.shape[1]],
        }
        if normalized:
            accessor["normalized"] = True
        if min_max and len(rows):
            low, high = column_extremes(rows) if extremes is None else extremes
            accessor["min"] = low.tolist()
            accessor["max"] = high.tolist()
        if sparse is not None:
            if len(sparse.indices):
                accessor["sparse"] = self._sparse_section(sparse, rows.dtype)
        else:
            accessor["bufferView"] = self._dense_view(rows, target)
        self.accessors.append(accessor)
        return len(self.accessors) - 1

    def add_sparse_accessor(self, sparse: SparseEncoding, accessor_type: str) -> int:
        """Append an accessor of ``sparse.count`` elements, all zero but ``sparse``'s rows, with no dense data
        (the values' dtype is the accessor's); returns its index."""
        values = np.asarray(sparse.values)
        accessor: dict[str, Any] = {
            "componentType": component_type_of(values.dtype),
            "count": int(sparse.count),
            "type": accessor_type,
        }
        if len(sparse.indices):
            accessor["sparse"] = self._sparse_section(sparse, values.dtype)
        self.accessors.append(accessor)
        return len(self.accessors) - 1

    def _dense_view(self, rows: np.ndarray, target: int | None) -> int:
        element_bytes = rows.shape[1] * rows.itemsize
        little = rows.astype(rows.dtype.newbyteorder("<"), copy=False)
        if target == ARRAY_BUFFER and element_bytes % 4:
            stride = element_bytes + (-element_bytes % 4)
            packed = np.zeros((len(rows), stride), dtype=np.uint8)
            packed[:, :element_bytes] = np.ascontiguousarray(little).view(np.uint8).reshape(len(rows), element_bytes)
            return self.add_view(_byte_view(packed), target, stride)
        return self.add_view(_byte_view(little), target)

    def _sparse_section(self, sparse: SparseEncoding, dtype: np.dtype) -> dict[str, Any]:
        indices = np.ascontiguousarray(sparse.indices, dtype=sparse.indices.dtype.newbyteorder("<"))
        values = np.ascontiguousarray(sparse.values, dtype=np.dtype(dtype).newbyteorder("<"))
        index_view = self.add_view(_byte_view(indices))
        return {
            "count": int(len(indices)),
            "indices": {"bufferView": index_view, "componentType": component_type_of(indices.dtype)},
            "values": {"bufferView": self.add_view(_byte_view(values))},
        }


def _byte_view(array: np.ndarray) -> memoryview:
    """The bytes of ``array`` (made contiguous), as a flat byte view: nothing copied when it already is."""
    return memoryview(np.ascontiguousarray(array)).cast("B")


def _rebased(accessor: dict[str, Any], view_base: int) -> dict[str, Any]:
    """A copy of ``accessor`` whose bufferView indices (dense and sparse) are shifted by ``view_base``."""
    out = dict(accessor)
    if "bufferView" in out:
        out["bufferView"] += view_base
    if "sparse" in out:
        sparse = out["sparse"]
        out["sparse"] = dict(
            sparse,
            indices=dict(sparse["indices"], bufferView=sparse["indices"]["bufferView"] + view_base),
            values=dict(sparse["values"], bufferView=sparse["values"]["bufferView"] + view_base),
        )
    return out


def write_all(out: BinaryIO, data: bytes | memoryview) -> None:
    """Write all of ``data`` to ``out`` (an unbuffered file may take a large write in parts)."""
    view = memoryview(data).cast("B")
    while len(view):
        view = view[out.write(view) :]


COPY_CHUNK = 1 << 26
"""Bytes one copy call moves at most (64 MiB), so an interruption is seen between calls."""


def copy_segment(segment: FileSegment, out: BinaryIO) -> None:
    """Copy ``segment`` to ``out`` at its current position, in the kernel (``copy_file_range``, then ``sendfile``)
    where the platform has it, through a small buffer otherwise."""
    src, dst = segment.file.fileno(), out.fileno()
    segment.file.flush()
    offset, left = segment.offset, segment.length
    for copy in (_copy_file_range, _sendfile):
        try:
            while left:
                moved = copy(src, dst, offset, min(left, COPY_CHUNK))
                if moved <= 0:
                    break
                offset, left = offset + moved, left - moved
        except (AttributeError, OSError) as error:  # not on this platform or file system: the next way
            if isinstance(error, OSError) and error.errno not in _UNSUPPORTED:
                raise
        if not left:
            return
    out.seek(0, os.SEEK_END)
    segment.file.seek(offset)
    while left:
        data = segment.file.read(min(left, 1 << 20))
        if not data:
            raise OSError(f"spooled buffer ended {left} bytes early")
        write_all(out, data)
        left -= len(data)


_UNSUPPORTED = frozenset({errno.EXDEV, errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.EBADF})


def _copy_file_range(src: int, dst: int, offset: int, count: int) -> int:
    return os.copy_file_range(src, dst, count, offset)


def _sendfile(src: int, dst: int, offset: int, count: int) -> int:
    return os.sendfile(dst, src, offset, count)


def _segment_bytes(segment: FileSegment) -> bytes:
    return os.pread(segment.file.fileno(), segment.length, segment.offset)
