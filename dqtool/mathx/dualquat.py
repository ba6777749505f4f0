"""Dual quaternions and the rigid + stretch split of skinning matrices, vectorised over leading axes.

A dual quaternion is ``(..., 8)`` float64: the real part ``(x, y, z, w)`` then the dual part ``(x, y, z, w)``, so
``dq[..., :4]`` is the rotation and ``dq[..., 4:]`` is ``½ (t, 0) · rotation``.  Matrices act on column vectors.
"""

from __future__ import annotations

import numpy as np

from . import quat

STRETCH_TOLERANCE = 1e-6
"""An entry of ``stretch - I`` larger than this counts as scale or shear (UsdSkel's ``GfIsClose`` tolerance)."""


def from_rotation_translation(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Rigid transforms ``p -> rotation(p) + translation`` as unit dual quaternions.

    Args:
        rotation: ``(..., 4)`` float64 unit quaternions xyzw.
        translation: ``(..., 3)`` float64.

    Returns:
        ``(..., 8)`` float64.
    """
    rotation = np.asarray(rotation, dtype=np.float64)
    translation = np.asarray(translation, dtype=np.float64)
    pure = np.concatenate([translation, np.zeros(translation.shape[:-1] + (1,))], axis=-1)
    return np.concatenate([rotation, 0.5 * quat.multiply(pure, rotation)], axis=-1)


def to_rotation_translation(dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit (or unnormalised) dual quaternions ``(..., 8)`` -> (rotation ``(..., 4)``, translation ``(..., 3)``)."""
    dq = normalize(dq)
    real, dual = dq[..., :4], dq[..., 4:]
    translation = 2.0 * quat.multiply(dual, quat.conjugate(real))[..., :3]
    return real.copy(), translation


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dual quaternion product ``a · b`` (apply b, then a), broadcasting ``(..., 8)``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    real = quat.multiply(a[..., :4], b[..., :4])
    dual = quat.multiply(a[..., :4], b[..., 4:]) + quat.multiply(a[..., 4:], b[..., :4])
    return np.concatenate([real, dual], axis=-1)


def conjugate(dq: np.ndarray) -> np.ndarray:
    """``(..., 8)`` -> quaternion conjugate of both parts: the inverse of a unit dual quaternion."""
    dq = np.asarray(dq, dtype=np.float64)
    return np.concatenate([quat.conjugate(dq[..., :4]), quat.conjugate(dq[..., 4:])], axis=-1)


def normalize(dq: np.ndarray) -> np.ndarray:
    """Divide both parts by the norm of the real part (``(..., 8)`` -> ``(..., 8)``; a zero real part stays zero)."""
    dq = np.asarray(dq, dtype=np.float64)
    norm = np.linalg.norm(dq[..., :4], axis=-1, keepdims=True)
    return dq / np.where(norm > 0, norm, 1.0)


def transform_points(dq: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply dual quaternions ``(..., 8)`` (normalised on the fly) to points ``(..., 3)``; broadcasting, float64."""
    rotation, translation = to_rotation_translation(dq)
    return quat.rotate(rotation, points) + translation


def polar_decompose(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split 3x3 matrices into ``m = rotation @ stretch``, stretch symmetric, as UsdSkel's ``GfMatrix4d::Factor``.

    For a negative determinant the rotation is the polar factor of ``-m`` and the stretch is negative definite
    (a point reflection folded into the scale), which is what UsdSkel's dual quaternion skinning does.  A
    singular matrix gets some rotation and a singular stretch (``m = R S`` still holds).

    Args:
        m: ``(..., 3, 3)`` float64.

    Returns:
        (rotation ``(..., 3, 3)`` with determinant +1, stretch ``(..., 3, 3)``), float64.
    """
    m = np.asarray(m, dtype=np.float64)
    u, sigma, vt = np.linalg.svd(m)
    rotation = u @ vt
    stretch = np.einsum("...ki,...k,...kj->...ij", vt, sigma, vt)
    flip = np.where(np.linalg.det(rotation) < 0, -1.0, 1.0)[..., None, None]
    return rotation * flip, stretch * flip


def from_matrices(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split affine matrices into a rigid dual quaternion and a bind-space stretch: ``m = rigid · stretch``.

    ``stretch = R⁻¹ · upper3x3(m)`` with ``R`` from :func:`polar_decompose`; the rigid part is rotation ``R``
    followed by the translation column of ``m``.

    Args:
        m: ``(..., 4, 4)`` float64 affine matrices (column vectors).

    Returns:
        (dq ``(..., 8)`` unit dual quaternions, stretch ``(..., 3, 3)``), float64.
    """
    m = np.asarray(m, dtype=np.float64)
    rotation, stretch = polar_decompose(m[..., :3, :3])
    dq = from_rotation_translation(quat.from_matrix3(rotation), m[..., :3, 3])
    return dq, stretch


def has_stretch(stretch: np.ndarray, tolerance: float = STRETCH_TOLERANCE) -> np.ndarray:
    """``(..., 3, 3)`` -> ``(...)`` bool: True where the stretch differs from the identity by more than tolerance."""
    return np.abs(stretch - np.eye(3)).max(axis=(-2, -1)) > tolerance
