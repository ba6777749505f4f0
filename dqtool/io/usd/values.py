"""USD values to model arrays and back: pxr <-> numpy conversions, prim names, polygons and per-point primvars.

Everything here works on its arguments alone (pxr objects or numpy arrays; the prim-name helpers author on the prim
they are given); the stage reader (:mod:`dqtool.io.usd.reader`) and the writers share it.  The input gate's checks on what usd-core hands over (finite
numbers, unit-able quaternions) are here too, so each reader part states its check in one call.
"""

from __future__ import annotations

import numpy as np

from ...model import MAX_MAGNITUDE

_CORNERS_AGREE = 1e-6


# ------------------------------------------------------------------------------------------------ pxr <-> numpy


def matrices_from_gf(values) -> np.ndarray:
    """A ``Vt.Matrix4dArray`` (or list of ``Gf.Matrix4d``) -> ``(J, 4, 4)`` float64 column-vector matrices."""
    array = np.array(values, dtype=np.float64).reshape(-1, 4, 4)  # one copy through the buffer, not one per matrix
    return np.swapaxes(array, -1, -2)


def matrix_from_gf(value) -> np.ndarray:
    """A ``Gf.Matrix4d`` (row-vector convention) -> ``(4, 4)`` float64 column-vector matrix."""
    return np.array(value, dtype=np.float64).reshape(4, 4).T


def transform_points(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(4, 4)`` matrix applied to ``(N, 3)`` points -> ``(N, 3)`` float64."""
    return np.asarray(points, np.float64) @ matrix[:3, :3].T + matrix[:3, 3]


def transform_normals(matrix: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normals through the inverse transpose of ``matrix``'s 3x3 part, renormalised.

    Returns:
        ``(unit normals (N, 3) float64, per-normal scale (N,) float64)``: the factor that made each unit, so that
        normal offsets can be mapped consistently (``offset @ M.T * scale``).
    """
    inverse_transpose = np.linalg.inv(matrix[:3, :3]).T
    mapped = np.asarray(normals, np.float64) @ inverse_transpose.T
    length = np.linalg.norm(mapped, axis=1)
    scale = np.where(length > 0, 1.0 / np.where(length > 0, length, 1.0), 0.0)
    return mapped * scale[:, None], scale


def gf_matrix(matrix: np.ndarray):
    """``(4, 4)`` column-vector matrix -> ``Gf.Matrix4d`` (row-vector convention)."""
    from pxr import Gf

    return Gf.Matrix4d(*np.asarray(matrix, np.float64).T.reshape(-1).tolist())


def vt_matrices(matrices: np.ndarray):
    """``(J, 4, 4)`` column-vector matrices -> ``Vt.Matrix4dArray``."""
    from pxr import Vt

    return Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(np.swapaxes(np.asarray(matrices, np.float64), -1, -2)))


def vt_array(kind: str, values: np.ndarray):
    """A numpy array as the Vt array type ``kind`` (``Vec3f``, ``Int``, ``Float``, ``Quatf``, ``Vec3h``...)."""
    from pxr import Vt

    dtype = {"Int": np.int32, "Vec3h": np.float16}.get(kind, np.float32)
    return getattr(Vt, f"{kind}Array").FromNumpy(np.ascontiguousarray(np.asarray(values), dtype=dtype))


# ---------------------------------------------------------------------------------------------------- prim names


def display_name(prim) -> str:
    """The name ``write_usd`` remembered for a prim whose name had to be made a valid identifier, else its name."""
    kept = prim.GetCustomDataByKey("dqtool:name")
    return str(kept) if kept is not None else str(prim.GetDisplayName() or prim.GetName())


def remembered(prim, key: str, names: list[str]) -> list[str]:
    """Original names ``write_usd`` kept in ``customData[key]`` when they fit ``names``, else ``names``."""
    kept = prim.GetCustomDataByKey(key)
    return [str(n) for n in kept] if kept is not None and len(kept) == len(names) else list(names)


def descendants(prim, predicate):
    from pxr import Usd

    return iter(Usd.PrimRange(prim, predicate))


def identifier(name: str, fallback: str = "prim") -> str:
    """``name`` as a valid prim name (``fallback`` when nothing of it is left)."""
    from pxr import Tf

    name = Tf.MakeValidIdentifier(str(name)) if name else ""
    return name if name and name != "_" else fallback


def remember_name(prim, original: str) -> None:
    """Keep ``original`` (``customData["dqtool:name"]``, and as displayName unless empty) when the prim name had
    to differ from it."""
    if original != prim.GetName():
        prim.SetCustomDataByKey("dqtool:name", str(original))
        if original:
            prim.SetDisplayName(str(original))


def remember_names(prim, key: str, originals: list[str], used: list[str]) -> None:
    """Keep ``originals`` in ``customData[key]`` when the identifiers ``used`` differ from them."""
    from pxr import Vt

    if [str(o) for o in originals] != list(used):
        prim.SetCustomDataByKey(key, Vt.StringArray([str(o) for o in originals]))


def unique_names(names: list[str], taken: set[str] | None = None) -> list[str]:
    """Valid, distinct prim names for ``names`` (``_1``, ``_2``.. appended to repeats and to ``taken`` ones)."""
    taken = set(taken or ())
    out = []
    for name in names:
        candidate, number = name, 1
        while candidate in taken:
            candidate, number = f"{name}_{number}", number + 1
        taken.add(candidate)
        out.append(candidate)
    return out


# ------------------------------------------------------------------------------------------- arrays and meshes


def local_from_skel_space(skel_space: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Joint-local transforms from skeleton-space ones.

    Args:
        skel_space: ``(J, 4, 4)`` float64 skeleton-space joint transforms.
        parents: ``(J,)`` int parent joint index or -1.

    Returns:
        ``(J, 4, 4)`` float64: ``inverse(skel_space[parent]) · skel_space[j]`` (``skel_space[j]`` at roots).
    """
    local = skel_space.copy()
    has_parent = parents >= 0
    local[has_parent] = np.linalg.inv(skel_space[parents[has_parent]]) @ skel_space[has_parent]
    return local


def fan_triangulate(counts: np.ndarray, corners: np.ndarray, flip: bool = False) -> np.ndarray:
    """Fan-triangulate polygons.

    Args:
        counts: ``(F,)`` int64 corners per face (faces with fewer than 3 are skipped).
        corners: ``(sum(counts),)`` int64 point index of each corner.
        flip: reverse the winding of every triangle.

    Returns:
        ``(3 * T,)`` int64 point indices, triangles ``(first, k, k + 1)`` of each face.
    """
    counts = np.asarray(counts, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(counts) else np.zeros(0, np.int64)
    per_face = np.maximum(counts - 2, 0)
    face = np.repeat(np.arange(len(counts)), per_face)
    step = np.arange(per_face.sum()) - np.repeat(np.cumsum(per_face) - per_face, per_face)
    first = starts[face]
    second, third = first + step + 1, first + step + 2
    if flip:
        second, third = third, second
    return np.asarray(corners, np.int64)[np.stack([first, second, third], axis=1)].reshape(-1)


def per_point_values(
    values: np.ndarray, interpolation: str, counts: np.ndarray, corners: np.ndarray, count: int
) -> tuple[np.ndarray | None, bool]:
    """A primvar as one value per point.

    Args:
        values: ``(V, C)`` float64 flattened primvar values.
        interpolation: ``constant``, ``uniform``, ``varying``, ``vertex`` or ``faceVarying``.
        counts: ``(F,)`` int64 faceVertexCounts; corners: ``(M,)`` int64 faceVertexIndices.
        count: the number of points N.

    Returns:
        ``(per-point values (N, C) float64 or None when the size does not fit, agree)``; for per-face and
        per-corner values ``agree`` says whether all corners of each point held the same value (the result is
        then exact; otherwise it is the mean over the point's corners, and points without a corner get zeros).
    """
    values = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
    if interpolation == "constant":
        return (np.repeat(values[:1], count, axis=0), True) if len(values) >= 1 else (None, False)
    if interpolation in ("vertex", "varying"):
        return (values, True) if len(values) == count else (None, False)
    if interpolation == "uniform":
        if len(values) != len(counts):
            return None, False
        values = np.repeat(values, counts, axis=0)
    elif len(values) != len(corners):
        return None, False
    sums = np.zeros((count, values.shape[1]))
    np.add.at(sums, corners, values)
    uses = np.bincount(corners, minlength=count).astype(np.float64)
    mean = sums / np.maximum(uses, 1.0)[:, None]
    agree = bool(np.all(np.abs(values - mean[corners]) <= _CORNERS_AGREE))
    return mean, agree


def first_unusable_row(values: np.ndarray) -> int | None:
    """Index of the first row (along axis 0) of ``values`` holding NaN, infinity or a magnitude beyond
    ``MAX_MAGNITUDE`` (the bound the glTF reader applies: squares and products of larger values overflow), None when
    every value is usable.

    Args:
        values: ``(N, ...)`` float array (points, normals, matrices...).
    """
    values = np.asarray(values)
    with np.errstate(over="ignore", invalid="ignore"):
        largest = np.max(np.abs(values)) if values.size else 0.0
    if largest <= MAX_MAGNITUDE:  # one pass on good input; NaN fails the comparison
        return None
    usable = (np.abs(values.reshape(len(values), -1)) <= MAX_MAGNITUDE).all(axis=1)
    return None if usable.all() else int(np.argmin(usable))


def unusable(row: np.ndarray) -> str:
    """What is wrong with a row :func:`first_unusable_row` found: ``not finite (NaN or infinity)`` or the value
    beyond ``MAX_MAGNITUDE``."""
    row = np.asarray(row, dtype=np.float64).reshape(-1)
    if not np.isfinite(row).all():
        return "not finite (NaN or infinity)"
    return f"{row[np.argmax(np.abs(row))]:g}, beyond the {MAX_MAGNITUDE:g} dqtool computes with"


def snap_time_codes(codes: np.ndarray) -> np.ndarray:
    """``(T,)`` float64 time codes with values within 1e-6 of an integer snapped to it, sorted and unique."""
    codes = np.asarray(codes, dtype=np.float64)
    nearest = np.round(codes)
    codes = np.sort(np.where(np.abs(codes - nearest) < 1e-6, nearest, np.round(codes, 9)))
    distinct = np.concatenate(([True], codes[1:] != codes[:-1]))[: len(codes)]  # np.unique imports numpy.ma
    return codes[distinct] + 0.0  # no negative zero
