"""``KHR_draco_mesh_compression`` decoded into plain accessors.

A Draco-compressed primitive keeps its accessors (count, componentType, type, normalized, min/max) but without
bytes: the extension names a bufferView of Draco data and, for each attribute it holds, the Draco attribute's
unique id.  :func:`decode_primitives` decodes each such primitive with DracoPy (a binding of Google's Draco
library), stores the decoded attributes and indices in one new buffer and points the primitive's accessors at
them, so that accessors are then read, and their values gated, as plain ones.  Attributes the extension does not
carry (morph targets, which KHR_draco_mesh_compression does not compress, and any other) stay plain accessors.

Draco decodes into its own vertex order: every attribute of the primitive is taken from the one decoded mesh, so
they stay consistent with each other and with the decoded indices.

DracoPy is the ``compression`` extra; a file that needs it without it installed is refused in one line naming the
extra. The decoding runs in a forked child (:func:`dqtool.io.forked.run_in_child`, one for all the file's
primitives: 8 to 35 ms on the shared 2-core machine, `benchmarks/RESULTS.md`), as the USD crate probe does: Draco is
C++ with a history of out-of-bounds reads on crafted files, and a crash there must be a refusal.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dqtool.errors import InputError
from dqtool.io import forked, memory
from dqtool.io.gltf.accessors import COMPONENT_DTYPES, TYPE_COMPONENTS, read_view_bytes

EXTENSION = "KHR_draco_mesh_compression"
EXTRA = "pip install 'dqtool[compression]'"


def compressed_primitives(doc: dict[str, Any]) -> list[tuple[int, int]]:
    """``(mesh, primitive)`` of every primitive stored with Draco compression and no uncompressed fallback (a file
    that only uses the extension, not requires it, may give every accessor a bufferView of plain data: that data is
    read instead, as a reader without Draco would)."""
    return [
        (m, p)
        for m, mesh in enumerate(doc.get("meshes", []))
        for p, primitive in enumerate(mesh.get("primitives", []))
        if EXTENSION in (primitive.get("extensions") or {}) and not _has_fallback(doc, primitive)
    ]


def _has_fallback(doc: dict[str, Any], primitive: dict[str, Any]) -> bool:
    accessors = doc.get("accessors", [])
    used = [*primitive.get("attributes", {}).values(), primitive.get("indices")]
    return EXTENSION not in doc.get("extensionsRequired", []) and all(
        not isinstance(i, int) or (0 <= i < len(accessors) and accessors[i].get("bufferView") is not None)
        for i in used
        if i is not None
    )


def decode_primitives(
    doc: dict[str, Any], buffers: list[bytes], budget: memory.Budget, path: Path
) -> tuple[dict[str, Any], list[bytes]]:
    """``doc`` and ``buffers`` with every Draco-compressed primitive's accessors pointing at decoded data.

    Args:
        doc: the document (checked by :func:`dqtool.io.gltf.gate.check_document`); not modified.
        buffers: the bytes of each buffer.
        budget: the decoded sizes the accessors declare are charged to it before each decode.
        path: the file, for messages.

    Returns:
        a shallow copy of ``doc`` (new ``accessors``, ``bufferViews``, ``buffers`` lists) and the buffers with the
        decoded one appended; both unchanged when no primitive is compressed.

    Raises:
        InputError: DracoPy missing, a malformed extension object, Draco data that does not decode (or crashes
            the decoder), or decoded data that does not match the accessors the primitive declares.
    """
    which = compressed_primitives(doc)
    if not which:
        return doc, buffers
    draco = _import_dracopy(path, *which[0])
    result = dict(doc)
    result["accessors"] = [dict(a) for a in doc.get("accessors", [])]
    result["bufferViews"] = list(doc.get("bufferViews", []))
    jobs = _jobs(doc, buffers, which, result["accessors"], budget, path)
    meshes = _decode_all(draco, jobs, path)
    decoded = bytearray()
    for job, mesh in zip(jobs, meshes, strict=True):
        for name, (unique, accessor) in job.targets.items():
            values = _matching(mesh.get(unique), accessor, name, unique, job.where, path)
            decoded.extend(b"\0" * (-len(decoded) % 4))
            view = {"buffer": len(buffers), "byteOffset": len(decoded), "byteLength": values.nbytes}
            result["bufferViews"].append(view)
            accessor.update(bufferView=len(result["bufferViews"]) - 1, byteOffset=0)
            accessor.pop("sparse", None)
            decoded.extend(values.tobytes())
    result["buffers"] = [*doc.get("buffers", []), {"byteLength": len(decoded)}]
    return result, [*buffers, bytes(decoded)]


INDICES = -1
"""The key under which the decoded mesh holds its triangle indices."""


def _import_dracopy(path: Path, mesh: int, primitive: int) -> Any:
    try:
        import DracoPy
    except ImportError:
        raise InputError(
            f"mesh {mesh} primitive {primitive} is stored with {EXTENSION}; reading it needs DracoPy ({EXTRA})",
            str(path),
        ) from None
    return DracoPy


def _extension(primitive: dict[str, Any], where: str, path: Path) -> dict[str, Any]:
    ext = primitive["extensions"][EXTENSION]
    view = ext.get("bufferView") if isinstance(ext, dict) else None
    attributes = ext.get("attributes") if isinstance(ext, dict) else None
    if not isinstance(view, int) or isinstance(view, bool) or not isinstance(attributes, dict):
        raise InputError(f"{where}: {EXTENSION} needs a bufferView index and an attributes object", str(path))
    for name, unique in attributes.items():
        if not isinstance(unique, int) or isinstance(unique, bool) or unique < 0:
            raise InputError(f"{where}: {EXTENSION} attribute {name} has an invalid id {unique!r}", str(path))
    return ext


def _targets(
    primitive: dict[str, Any],
    ext: dict[str, Any],
    accessors: list[dict[str, Any]],
    done: set[int],
    where: str,
    path: Path,
) -> dict[str, tuple[int, dict[str, Any]]]:
    """``{attribute name: (Draco unique id, the accessor dict to rewrite)}``, the indices under ``"indices"``."""
    wanted = {name: (unique, primitive["attributes"].get(name)) for name, unique in ext["attributes"].items()}
    if primitive.get("indices") is not None:
        wanted["indices"] = (INDICES, primitive["indices"])
    targets = {}
    for name, (unique, index) in wanted.items():
        if not isinstance(index, int) or not 0 <= index < len(accessors):
            raise InputError(f"{where}: {EXTENSION} attribute {name} has no accessor in the primitive", str(path))
        if index in done:
            raise InputError(f"{where}: accessor {index} is decoded from two Draco primitives", str(path))
        accessor = accessors[index]
        if accessor.get("componentType") not in COMPONENT_DTYPES or accessor.get("type") not in TYPE_COMPONENTS:
            raise InputError(f"{where}: {name} accessor {index} has an unknown componentType or type", str(path))
        done.add(index)
        targets[name] = (unique, accessor)
    return targets


def _declared_bytes(accessor: dict[str, Any]) -> float:
    count = accessor.get("count")
    count = count if isinstance(count, int) and count > 0 else 0
    return float(count) * TYPE_COMPONENTS[accessor["type"]] * COMPONENT_DTYPES[accessor["componentType"]].itemsize


@dataclass
class _Job:
    """One compressed primitive: where it is, its Draco bytes, and the accessors its decoded attributes fill."""

    where: str
    data: bytes
    targets: dict[str, tuple[int, dict[str, Any]]]


def _jobs(
    doc: dict[str, Any],
    buffers: list[bytes],
    which: list[tuple[int, int]],
    accessors: list[dict[str, Any]],
    budget: memory.Budget,
    path: Path,
) -> list[_Job]:
    """Every compressed primitive's extension checked, its declared decoded size charged, its bytes sliced."""
    jobs, done = [], set()
    for m, p in which:
        where = f"mesh {m} primitive {p}"
        primitive = doc["meshes"][m]["primitives"][p]
        ext = _extension(primitive, where, path)
        targets = _targets(primitive, ext, accessors, done, where, path)
        budget.charge(sum(_declared_bytes(a) for _, a in targets.values()), f"{where}: decoding its Draco data")
        source = read_view_bytes(doc, buffers, ext["bufferView"], f"{where}: {EXTENSION}", path)
        jobs.append(_Job(where, bytes(source), targets))
    return jobs


def _decode_all(draco: Any, jobs: list[_Job], path: Path) -> list[dict[int, np.ndarray]]:
    """Each job's ``{unique id: (N, C) array}`` (``INDICES``: the flat triangle indices), decoded in one forked
    child; when that child fails, each job again in its own, to name the primitive whose data is at fault."""

    def decode_each(batch: list[_Job]) -> list[dict[int, np.ndarray] | str]:
        return [_decode_or_message(draco, job) for job in batch]

    try:
        results = forked.run_in_child(lambda: decode_each(jobs), EXTENSION)
    except forked.ChildFailed as exc:
        if len(jobs) == 1:
            raise InputError(f"{jobs[0].where}: the Draco data cannot be decoded ({exc})", str(path)) from None
        return [_decode_all(draco, [job], path)[0] for job in jobs]
    for job, outcome in zip(jobs, results, strict=True):
        if isinstance(outcome, str):
            raise InputError(f"{job.where}: the Draco data cannot be decoded ({outcome})", str(path))
    return results


def _decode_or_message(draco: Any, job: _Job) -> dict[int, np.ndarray] | str:
    """The decoded arrays of one job, or the decoder's message refusing its bytes."""
    try:
        mesh = draco.decode(job.data)
    except Exception as exc:  # DracoPy's refusal, whatever its class (FileTypeException, ValueError, ...)
        return str(exc) or type(exc).__name__
    arrays = {INDICES: np.asarray(getattr(mesh, "faces", np.zeros((0, 3)))).reshape(-1)}
    for unique, _ in job.targets.values():
        attribute = mesh.get_attribute_by_unique_id(unique) if unique != INDICES else None
        if attribute is not None:
            arrays[unique] = np.asarray(attribute["data"])
    return arrays


def _matching(
    values: np.ndarray | None, accessor: dict[str, Any], name: str, unique: int, where: str, path: Path
) -> np.ndarray:
    """The decoded values as the accessor stores them: its count, component count and component type."""
    if values is None:
        raise InputError(f"{where}: the Draco data has no attribute {unique} for {name}", str(path))
    components = TYPE_COMPONENTS[accessor["type"]]
    dtype = COMPONENT_DTYPES[accessor["componentType"]]
    values = values.reshape(len(values), -1)
    if values.shape != (accessor.get("count"), components):
        raise InputError(
            f"{where}: Draco decodes {name} as {values.shape[0]} elements of {values.shape[1]} components, "
            f"the accessor says {accessor.get('count')} of {components}",
            str(path),
        )
    if (values.dtype.kind == "f") != (dtype.kind == "f"):
        raise InputError(
            f"{where}: Draco decodes {name} as {values.dtype}, the accessor says {dtype} ({accessor['componentType']})",
            str(path),
        )
    if dtype.kind != "f" and values.size:
        low, high = np.iinfo(dtype).min, np.iinfo(dtype).max
        if values.min() < low or values.max() > high:
            raise InputError(
                f"{where}: Draco decodes {name} with values {values.min()}..{values.max()}, outside {dtype}", str(path)
            )
    return np.ascontiguousarray(values, dtype=dtype)
