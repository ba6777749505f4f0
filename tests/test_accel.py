"""The compiled kernels (numba) against the numpy path: same results to 1e-6 of the model size on every shared
asset and on synthetic rigs that hit the corner cases (scale, zero weights, repeated joints, K = 1)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import GLTF_ASSETS, USD_ASSETS, asset_id

from dqtool.animation import model_size
from dqtool.io import files
from dqtool.skinning import accel
from dqtool.skinning.base import SkinningJob
from dqtool.skinning.compensation import dqs_bc
from dqtool.skinning.dqs import dqs
from dqtool.skinning.lbs import lbs
from dqtool.skinning.pipeline import pose_asset
from dqtool.skinning.radii import joint_radii

pytest.importorskip("numba")

METHODS = ("lbs", "dqs", "dqs-bc")


def posed(asset, method: str, mode: str, monkeypatch) -> list:
    monkeypatch.setenv(accel.ENV, mode)
    animation = 0 if asset.animations else None
    if animation is None:
        times = np.zeros(1)
    else:
        clip = asset.animations[0]
        times = np.linspace(clip.start, clip.end, 7)
    return pose_asset(asset, method, animation, times)


def usable(paths):
    for path in paths:
        try:
            asset = files.load(path)
        except Exception:
            continue
        if any(True for _ in asset.skinned_instances()):
            yield pytest.param(path, id=asset_id(path))


@pytest.mark.parametrize("path", list(usable(GLTF_ASSETS + USD_ASSETS)))
def test_kernels_match_numpy_on_every_shared_asset(path, monkeypatch):
    asset = files.load(path)
    size = model_size(asset)
    for method in METHODS:
        reference = posed(asset, method, "numpy", monkeypatch)
        compiled = posed(asset, method, "numba", monkeypatch)
        for a, b in zip(reference, compiled, strict=True):
            for name in ("positions", "normals", "tangents"):
                x, y = getattr(a.deformed, name), getattr(b.deformed, name)
                assert (x is None) == (y is None), (method, name)
                if x is not None:
                    scale = size if name == "positions" else 1.0
                    assert np.abs(x - y).max() <= 1e-6 * scale, (method, name)
            if method == "dqs-bc":
                assert a.deformed.stats["compensated_vertices"] == b.deformed.stats["compensated_vertices"]
                assert a.deformed.stats["max_offset"] == pytest.approx(b.deformed.stats["max_offset"], abs=1e-9)


def corner_case_job(influences: int, seed: int = 0) -> SkinningJob:
    """A random rig with stretched joints on one frame, vertices without weight, one-bone vertices, a joint
    listed twice, normals and tangents."""
    from dqtool.mathx import quat

    rng = np.random.default_rng(seed)
    joints, frames, n = 12, 3, 600
    parents = np.array([-1] + [int(rng.integers(0, j)) for j in range(1, joints)])
    bind = quat.compose(rng.normal(size=(joints, 3)), quat.normalize(rng.normal(size=(joints, 4))), np.ones(3))
    skin = quat.compose(
        rng.normal(scale=0.2, size=(frames, joints, 3)),
        quat.normalize(rng.normal(size=(frames, joints, 4))),
        np.ones(3),
    )
    skin[1, 3, :3, :3] = skin[1, 3, :3, :3] @ np.diag([1.5, 0.7, 1.0])
    skin[1, 5, :3, :3] = skin[1, 5, :3, :3] @ np.diag([-1.0, 1.0, 1.0])  # a mirror
    ids = np.argsort(rng.random((n, joints)), axis=1)[:, :influences]
    weights = rng.random((n, influences)) ** 2
    weights /= weights.sum(axis=1, keepdims=True)
    weights[:50] = 0.0
    weights[50:100, 1:] = 0.0
    if influences > 2:
        ids[100:150, -1] = ids[100:150, 0]
    positions = rng.normal(size=(n, 3))
    return SkinningJob(
        positions, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), ids, weights, skin, skin @ bind, parents, bind
    )


@pytest.mark.parametrize("influences", [1, 2, 4, 6])
def test_kernels_match_numpy_on_corner_cases(influences, monkeypatch):
    job = corner_case_job(influences)
    for method in (lbs, dqs, dqs_bc):
        monkeypatch.setenv(accel.ENV, "numpy")
        a = method(dataclasses.replace(job, cache={}))
        monkeypatch.setenv(accel.ENV, "numba")
        b = method(dataclasses.replace(job, cache={}))
        for name in ("positions", "normals", "tangents"):
            assert np.abs(getattr(a, name) - getattr(b, name)).max() <= 1e-9, (method.__name__, name)
    positions = job.positions
    numpy_radii = joint_radii(positions, job.joints, job.weights, job.rest_globals, job.joint_parents, compiled=False)
    compiled_radii = joint_radii(positions, job.joints, job.weights, job.rest_globals, job.joint_parents, compiled=True)
    assert np.abs(numpy_radii - compiled_radii).max() <= 1e-9


def test_morphed_positions_with_a_frame_axis(monkeypatch):
    job = corner_case_job(4, seed=1)
    rng = np.random.default_rng(2)
    job = dataclasses.replace(job, positions=job.positions + rng.normal(scale=0.1, size=(3,) + job.positions.shape))
    monkeypatch.setenv(accel.ENV, "numpy")
    a = dqs_bc(dataclasses.replace(job, cache={}))
    monkeypatch.setenv(accel.ENV, "numba")
    b = dqs_bc(dataclasses.replace(job, cache={}))
    assert np.abs(a.positions - b.positions).max() <= 1e-9


def test_the_choice(monkeypatch):
    monkeypatch.setenv(accel.ENV, "numpy")
    assert not accel.use_kernels(10**9)
    monkeypatch.setenv(accel.ENV, "numba")
    assert accel.use_kernels(1)
    monkeypatch.setenv(accel.ENV, "auto")
    assert not accel.use_kernels(1000)
    assert accel.use_kernels(accel.AUTO_VERTEX_FRAMES)
    assert accel.use_kernels(10**6, threshold=10**6)
    cache: dict = {}
    accel.decide(cache, True)  # a bake's decision holds for each of its batches
    assert accel.use_kernels(1000, cache)
    accel.decide(cache, False)
    assert not accel.use_kernels(10**9, cache)


def test_a_bake_goes_where_it_costs_less(monkeypatch):
    """By cost: a small bake stays on numpy while loading the kernels would cost more than it, a corrective one
    (dearer per vertex-frame on numpy) goes over sooner, and once the kernels are loaded every bake takes them."""
    monkeypatch.setattr(accel, "loaded", lambda: False)
    assert not accel.cheaper_on_kernels(380_000, "corrective")  # a CesiumMan-sized rig x 121 frames
    assert not accel.cheaper_on_kernels(2_000_000, "corrective")
    assert not accel.cheaper_on_kernels(4_000_000, "full")
    assert accel.cheaper_on_kernels(4_000_000, "corrective")
    assert accel.cheaper_on_kernels(24_000_000, "full")
    monkeypatch.setattr(accel, "loaded", lambda: True)
    assert accel.cheaper_on_kernels(1000, "full") and accel.cheaper_on_kernels(1000, "corrective")


@pytest.mark.parametrize("path", [p for p in usable(GLTF_ASSETS)])
def test_corrective_deltas_match_numpy(path, monkeypatch):
    from dqtool.bake.morph import corrective_deltas

    asset = files.load(path)
    size = model_size(asset)
    posed_items = posed(asset, "dqs-bc", "numpy", monkeypatch)
    primitives = [asset.meshes[i.instance.mesh].primitives[i.primitive_index] for i in posed_items]
    for primitive, item in zip(primitives, posed_items):
        a = corrective_deltas(primitive, item, size, compiled=False)
        b = corrective_deltas(primitive, item, size, compiled=True)
        assert a[2] == b[2]
        assert np.abs(a[0] - b[0]).max() <= 1e-6 * size
        assert (a[1] is None) == (b[1] is None)
        if a[1] is not None:
            assert np.abs(a[1] - b[1]).max() <= 1e-6


def test_corrective_deltas_of_rotations_only_match_numpy(monkeypatch):
    """The bent cylinder's joints are rotations: both paths give the normals the positions' inverse."""
    from dqtool.bake.corrective import all_rotations
    from dqtool.bake.morph import corrective_deltas
    from fixtures.rigs import bent_cylinder

    asset = bent_cylinder(rings=24, segments=16)
    size = model_size(asset)
    (item,) = posed(asset, "dqs-bc", "numpy", monkeypatch)
    assert all_rotations(np.asarray(item.skin_matrices))
    primitive = asset.meshes[item.instance.mesh].primitives[item.primitive_index]
    a = corrective_deltas(primitive, item, size, compiled=False)
    b = corrective_deltas(primitive, item, size, compiled=True)
    assert a[2] == b[2]
    assert np.abs(a[0] - b[0]).max() <= 1e-6 * size
    assert np.abs(a[1] - b[1]).max() <= 1e-6
    assert np.abs(a[1]).max() > 1e-3  # the normals do get deltas


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # numpy's path divides by det = 0
def test_corrective_fallback_for_a_degenerate_matrix(monkeypatch):
    """A joint scaled to nothing: the kernel leaves those vertex-frames to the pseudo-inverse, as numpy does."""
    from dqtool.bake.morph import corrective_deltas
    from dqtool.model import Primitive
    from dqtool.skinning.pipeline import PosedPrimitive

    job = corner_case_job(2, seed=3)
    skin = job.skin_matrices.copy()
    skin[0, :, :3, :3] = skin[0, :, :3, :3] @ np.diag([1.0, 1.0, 0.0])  # frame 0 flattens every joint: singular
    job = dataclasses.replace(job, skin_matrices=skin)
    monkeypatch.setenv(accel.ENV, "numpy")
    deformed = dqs_bc(dataclasses.replace(job, cache={}))
    primitive = Primitive(positions=job.positions, normals=job.normals, joints=job.joints, weights=job.weights)
    item = PosedPrimitive(None, 0, deformed, skin)
    a = corrective_deltas(primitive, item, 1.0, compiled=False)
    b = corrective_deltas(primitive, item, 1.0, compiled=True)
    assert a[2] == b[2] > 0
    assert np.abs(a[0] - b[0]).max() <= 1e-5
    assert np.abs(a[1] - b[1]).max() <= 1e-5


def test_output_memory_is_reused_only_once_given_back():
    from dqtool.skinning.base import REUSE_BYTES, OutputPool

    pool = OutputPool()
    shape = (4, REUSE_BYTES // 96 + 1, 3)
    first = pool.array(shape)
    first[:] = 1.0
    view = first[2]
    del first
    second = pool.array(shape)  # the first one was never given back: its memory is still the caller's
    assert not np.shares_memory(second, view)
    assert np.all(view == 1.0)
    address = second.__array_interface__["data"][0]
    pool.give_back(second[1:], second)  # twice, through a view and itself: kept once
    third, fourth = pool.array(shape), pool.array(shape)
    assert third.__array_interface__["data"][0] == address
    assert not np.shares_memory(third, fourth)
    pool.give_back(np.empty(shape), None)  # not the pool's: ignored
    assert not any(np.shares_memory(pool.array(shape), a) for a in (third, fourth, view))
    small = pool.array((2, 3))
    pool.give_back(small)
    assert not np.shares_memory(pool.array((2, 3)), small)  # small outputs are never pooled


def test_a_result_left_in_a_with_block_goes_back_to_the_pool():
    from dqtool.skinning.base import OUTPUTS, REUSE_BYTES, Deformed, output_array, release_buffers

    release_buffers()
    shape = (4, REUSE_BYTES // 96 + 1, 3)
    with Deformed(output_array(shape), output_array(shape)) as result:
        addresses = {a.__array_interface__["data"][0] for a in (result.positions, result.normals)}
    again = {output_array(shape).__array_interface__["data"][0] for _ in range(2)}
    assert again == addresses
    release_buffers()
    assert not OUTPUTS._free


def test_a_bakes_batches_write_into_the_memory_the_previous_batch_gave_back(monkeypatch):
    from dqtool.bake.sampling import BakeOptions, clip_times, posed_batches
    from dqtool.skinning import base
    from fixtures.rigs import bent_cylinder

    monkeypatch.setattr(base, "REUSE_BYTES", 0)  # every output through the pool, whatever its size
    monkeypatch.setenv(accel.ENV, "numpy")  # the bake and the reference pose on one path (a clip may take the kernels)
    base.release_buffers()
    asset = bent_cylinder(rings=8, segments=8, frames=13)
    options = BakeOptions(fps=30.0, animations=[0], batch_frames=4)
    ((animation, times),) = clip_times(asset, options)
    addresses, copies, batches = [], [], []
    for frames, posed in posed_batches(asset, options, animation, times):
        positions = posed[0].deformed.positions
        if positions.shape[0] == 4:
            addresses.append(positions.__array_interface__["data"][0])
        copies.append(positions.copy())
        batches.append(times[frames])
    assert len(addresses) >= 2 and len(set(addresses)) == 1
    for batch_times, got in zip(batches, copies):  # reuse changes no value (each batch posed afresh, same shape)
        np.testing.assert_array_equal(got, pose_asset(asset, "dqs-bc", animation, batch_times)[0].deformed.positions)
    base.release_buffers()


def test_pair_offsets_kernel_matches_numpy(monkeypatch):
    from dqtool.skinning.compensation import Compensation

    job = corner_case_job(4, seed=5)
    monkeypatch.setenv(accel.ENV, "numpy")
    a = Compensation(dataclasses.replace(job, cache={}))
    monkeypatch.setenv(accel.ENV, "numba")
    b = Compensation(dataclasses.replace(job, cache={}))
    assert np.abs(a.directions - b.directions).max() <= 1e-12
    assert a.stats()["compensated_vertices"] == b.stats()["compensated_vertices"]
    assert a.stats()["max_offset"] == pytest.approx(b.stats()["max_offset"], abs=1e-12)
