"""Corrective deltas on numpy (dqtool.bake.corrective) against the straightforward formula, per vertex-frame."""

from __future__ import annotations

import numpy as np
import pytest

from dqtool.bake.corrective import ROTATION_TOLERANCE, all_rotations, corrective_deltas
from dqtool.mathx import quat
from dqtool.model import Primitive
from dqtool.skinning.base import Deformed
from dqtool.skinning.pipeline import PosedPrimitive

SIZE = 2.0


def unit(vectors: np.ndarray) -> np.ndarray:
    return vectors / np.linalg.norm(vectors, axis=-1, keepdims=True)


def random_rig(rigid: bool, seed: int = 0, frames: int = 5, n: int = 700, joints: int = 9):
    """A random rig and a target pose: rotations only (``rigid``), or with stretched, shrunk and mirrored
    joints; one-bone vertices, weightless slots and a joint listed twice."""
    rng = np.random.default_rng(seed)
    skin = quat.compose(
        rng.normal(scale=0.3, size=(frames, joints, 3)),
        quat.normalize(rng.normal(size=(frames, joints, 4))),
        np.ones(3),
    )
    if not rigid:
        skin[1, 2, :3, :3] = skin[1, 2, :3, :3] @ np.diag([1.6, 0.6, 1.0])
        skin[2, 4, :3, :3] = skin[2, 4, :3, :3] @ np.diag([-1.0, 1.0, 1.0])
        skin[3, :, :3, :3] *= 0.5
    ids = np.argsort(rng.random((n, joints)), axis=1)[:, :4]
    ids[60:80, 3] = ids[60:80, 0]
    weights = rng.random((n, 4)) ** 2
    weights /= weights.sum(axis=1, keepdims=True)
    weights[:40, 1:] = 0.0
    base = rng.normal(size=(n, 3))
    normals = unit(rng.normal(size=(n, 3)))
    posed = Deformed(rng.normal(size=(frames, n, 3)), unit(rng.normal(size=(frames, n, 3))), None)
    primitive = Primitive(positions=base, normals=normals, joints=ids, weights=weights)
    return primitive, PosedPrimitive(None, 0, posed, skin)


def straightforward(primitive: Primitive, posed: PosedPrimitive, size: float, with_normals: bool = True):
    """``A^-1 (p* - b) - p`` and ``normalize(B^-1 n*) - n`` with LAPACK's inverse (the pseudo-inverse where
    ``A`` is ill-conditioned), ``B`` the blend of the joints' ``M^-T``; zero for one-bone vertices and below the
    thresholds.  ``with_normals`` False: normals None (a singular joint has no ``M^-T``)."""
    skin, joints, weights = posed.skin_matrices, primitive.joints, primitive.weights
    blended = np.einsum("nk,fnkij->fnij", weights, skin[:, joints, :3, :])
    upper = blended[..., :3]
    scale = np.linalg.norm(upper, axis=(-2, -1)) / np.sqrt(3.0)
    bad = np.abs(np.linalg.det(upper)) < 1e-9 * scale**3
    inverse = np.where(
        bad[..., None, None], np.linalg.pinv(upper), np.linalg.inv(np.where(bad[..., None, None], np.eye(3), upper))
    )
    offset = posed.deformed.positions - blended[..., 3]
    positions = np.einsum("fnij,fnj->fni", inverse, offset) - primitive.positions
    positions[np.linalg.norm(positions, axis=-1) < 1e-7 * size] = 0.0
    single = (weights > 0).sum(axis=1) <= 1
    positions[:, single] = 0.0
    if not with_normals:
        return positions, None, int(bad.sum())
    normal_matrices = np.linalg.inv(skin[..., :3, :3]).transpose(0, 1, 3, 2)
    b = np.einsum("nk,fnkij->fnij", weights, normal_matrices[:, joints])
    wanted = np.einsum("fnij,fnj->fni", np.linalg.inv(b), posed.deformed.normals)
    normals = wanted / np.linalg.norm(wanted, axis=-1, keepdims=True) - primitive.normals
    normals[np.linalg.norm(normals, axis=-1) < 1e-7] = 0.0
    normals[:, single] = 0.0
    return positions, normals, int(bad.sum())


@pytest.mark.parametrize("rigid", [True, False], ids=["rotations", "scaled and mirrored"])
def test_the_block_path_equals_the_straightforward_formula(rigid):
    primitive, posed = random_rig(rigid)
    assert all_rotations(posed.skin_matrices) == rigid
    positions, normals, fallbacks = corrective_deltas(primitive, posed, SIZE)
    expected_positions, expected_normals, expected_fallbacks = straightforward(primitive, posed, SIZE)
    assert fallbacks == expected_fallbacks == 0
    np.testing.assert_allclose(positions, expected_positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(normals, expected_normals, rtol=0, atol=1e-9)
    assert (positions[:, :40] == 0).all() and (normals[:, :40] == 0).all()  # the one-bone vertices
    assert np.abs(positions).max() > 0.1 and np.abs(normals).max() > 0.1


@pytest.mark.parametrize("off", [ROTATION_TOLERANCE / 10, ROTATION_TOLERANCE * 10])
def test_joints_off_a_rotation_by_less_than_the_tolerance_share_the_positions_inverse(off):
    """Rotations scaled by up to ``1 +- off`` per joint and frame: within the tolerance the normals reuse the
    positions' inverse and stay within rounding of the exact blend, beyond it they take the exact blend."""
    primitive, posed = random_rig(True, seed=2)
    skin = posed.skin_matrices.copy()
    scale = 1.0 + np.random.default_rng(3).uniform(-1, 1, size=skin.shape[:2]) * off / 2
    skin[:, :, :3, :3] *= scale[..., None, None]
    posed = PosedPrimitive(None, 0, posed.deformed, skin)
    assert all_rotations(skin) == (off < ROTATION_TOLERANCE)
    positions, normals, _ = corrective_deltas(primitive, posed, SIZE)
    expected_positions, expected_normals, _ = straightforward(primitive, posed, SIZE)
    np.testing.assert_allclose(positions, expected_positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(normals, expected_normals, rtol=0, atol=1e-8)


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
@pytest.mark.parametrize("rigid", [True, False], ids=["rotations", "scaled and mirrored"])
def test_singular_blends_take_the_pseudo_inverse(rigid):
    """A frame whose joints all flatten one direction (and so every blend): the least-squares deltas there."""
    primitive, posed = random_rig(rigid, seed=4)
    skin = posed.skin_matrices.copy()
    skin[0, :, :3, :3] = skin[0, :, :3, :3] @ np.diag([1.0, 1.0, 0.0])
    posed = PosedPrimitive(None, 0, posed.deformed, skin)
    assert not all_rotations(skin)
    positions, normals, fallbacks = corrective_deltas(primitive, posed, SIZE)
    expected_positions, _, expected_fallbacks = straightforward(primitive, posed, SIZE, with_normals=False)
    assert fallbacks == expected_fallbacks == len(primitive.weights)
    np.testing.assert_allclose(positions, expected_positions, rtol=0, atol=1e-9)
    assert np.isfinite(normals).all()
