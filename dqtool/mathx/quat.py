"""Quaternions and 4x4 transforms, vectorised over any leading axes.

Quaternions are ``(..., 4)`` float64 ``(x, y, z, w)``; matrices ``(..., 4, 4)`` act on column vectors.
"""

from __future__ import annotations

import numpy as np


def normalize(q: np.ndarray) -> np.ndarray:
    """``(..., 4)`` -> unit quaternions (a zero quaternion becomes identity)."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    out = np.where(n > 0, q / np.where(n > 0, n, 1.0), 0.0)
    out[..., 3] = np.where(n[..., 0] > 0, out[..., 3], 1.0)
    return out


def conjugate(q: np.ndarray) -> np.ndarray:
    """``(..., 4)`` -> ``(..., 4)`` conjugate (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a · b`` (apply b, then a), broadcasting ``(..., 4)``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``(..., 3)`` by unit quaternions ``(..., 4)`` (broadcasting)."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u = q[..., :3]
    t = 2.0 * np.cross(u, v)
    return v + q[..., 3:4] * t + np.cross(u, t)


def to_matrix3(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` -> rotation matrices ``(..., 3, 3)``."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    # fmt: off
    m = np.stack(
        [
            1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
        ],
        axis=-1,
    )
    # fmt: on
    return m.reshape(q.shape[:-1] + (3, 3))


def from_matrix3(m: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> unit quaternions ``(..., 4)`` with ``w >= 0`` (Shepperd's method)."""
    m = np.asarray(m, dtype=np.float64)
    shape = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    trace = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    diag = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    choice = np.where(trace > diag.max(axis=1), 3, diag.argmax(axis=1))
    q = np.empty((len(m), 4))
    for case in range(4):
        sel = choice == case
        if not sel.any():
            continue
        s = m[sel]
        if case == 3:
            r = np.sqrt(np.maximum(1.0 + s[:, 0, 0] + s[:, 1, 1] + s[:, 2, 2], 0.0)) * 2
            q[sel] = np.stack(
                [(s[:, 2, 1] - s[:, 1, 2]) / r, (s[:, 0, 2] - s[:, 2, 0]) / r, (s[:, 1, 0] - s[:, 0, 1]) / r, r / 4],
                axis=1,
            )
        else:
            i, j, k = case, (case + 1) % 3, (case + 2) % 3
            r = np.sqrt(np.maximum(1.0 + s[:, i, i] - s[:, j, j] - s[:, k, k], 0.0)) * 2
            part = np.empty((len(s), 4))
            part[:, i] = r / 4
            part[:, j] = (s[:, j, i] + s[:, i, j]) / r
            part[:, k] = (s[:, k, i] + s[:, i, k]) / r
            part[:, 3] = (s[:, k, j] - s[:, j, k]) / r
            q[sel] = part
    q = normalize(q)
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    return q.reshape(shape + (4,))


def slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Shortest-path spherical interpolation between unit quaternions.

    Args:
        a, b: ``(..., 4)`` unit quaternions.
        t: ``(...)`` or broadcastable parameter in [0, 1].

    Returns:
        ``(..., 4)`` unit quaternions.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-8
    safe = np.where(near, 1.0, sin_theta)
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    wb = np.where(near, t, np.sin(t * theta) / safe)
    return normalize(wa * a + wb * b)


def compose(translation: np.ndarray, rotation: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """TRS -> matrices ``T · R · S``.

    Args:
        translation: ``(..., 3)``; rotation: ``(..., 4)`` unit xyzw; scale: ``(..., 3)``.

    Returns:
        ``(..., 4, 4)`` float64.
    """
    translation = np.asarray(translation, dtype=np.float64)
    rotation = np.asarray(rotation, dtype=np.float64)
    scale = np.asarray(scale, dtype=np.float64)
    shape = np.broadcast_shapes(translation.shape[:-1], rotation.shape[:-1], scale.shape[:-1])
    m = np.zeros(shape + (4, 4))
    m[..., :3, :3] = to_matrix3(rotation) * scale[..., None, :]
    m[..., :3, 3] = translation
    m[..., 3, 3] = 1.0
    return m


def decompose(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Matrices ``(..., 4, 4)`` -> (translation ``(..., 3)``, rotation ``(..., 4)``, scale ``(..., 3)``).

    Exact for ``T · R · S`` matrices; for sheared matrices it returns the closest such product (polar-style, via
    column norms).  A negative determinant puts the reflection into the x scale.
    """
    m = np.asarray(m, dtype=np.float64)
    translation = m[..., :3, 3].copy()
    upper = m[..., :3, :3]
    scale = np.linalg.norm(upper, axis=-2)
    sign = np.where(np.linalg.det(upper) < 0, -1.0, 1.0)
    scale[..., 0] *= sign
    safe = np.where(np.abs(scale) > 1e-30, scale, 1.0)
    rot = upper / safe[..., None, :]
    u, _, vt = np.linalg.svd(rot)
    rot = u @ vt
    return translation, from_matrix3(rot), scale
