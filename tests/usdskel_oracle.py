"""UsdSkel's C++ skinning (usd-core) as the test oracle for a SkinningJob, one frame at a time.

UsdSkel uses row vectors, so dqtool's column-vector matrices go in transposed; points, normals and weights are
float32 on its side.
"""

from __future__ import annotations

import numpy as np
from pxr import Gf, UsdSkel, Vt

from dqtool.skinning.base import SkinningJob


def _frame(array: np.ndarray, frame: int) -> np.ndarray:
    return np.asarray(array if np.ndim(array) == 2 else array[frame], dtype=np.float32)


def _influences(job: SkinningJob):
    return (
        Vt.IntArray.FromNumpy(job.joints.astype(np.int32).ravel()),
        Vt.FloatArray.FromNumpy(job.weights.astype(np.float32).ravel()),
        job.joints.shape[1],
    )


def skin_points(job: SkinningJob, frame: int, method: str) -> np.ndarray:
    """``(N, 3)`` float64 positions of ``frame`` by ``UsdSkel.SkinPoints`` (``method``: a UsdSkel.Tokens name)."""
    points = Vt.Vec3fArray.FromNumpy(_frame(job.positions, frame))
    xforms = Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(job.skin_matrices[frame].transpose(0, 2, 1)))
    assert UsdSkel.SkinPoints(getattr(UsdSkel.Tokens, method), Gf.Matrix4d(1), xforms, *_influences(job), points, True)
    return np.array(points, dtype=np.float64)


def skin_normals(job: SkinningJob, frame: int, method: str) -> np.ndarray:
    """``(N, 3)`` float64 normals of ``frame`` by ``UsdSkel.SkinNormals``, given each joint's upper 3x3."""
    normals = Vt.Vec3fArray.FromNumpy(_frame(job.normals, frame))
    xforms = Vt.Matrix3dArray.FromNumpy(np.ascontiguousarray(job.skin_matrices[frame, :, :3, :3].transpose(0, 2, 1)))
    assert UsdSkel.SkinNormals(
        getattr(UsdSkel.Tokens, method), Gf.Matrix3d(1), xforms, *_influences(job), normals, True
    )
    return np.array(normals, dtype=np.float64)
