"""Bakes stream their output: glTF morph targets spooled to disk batch by batch give the file a bake held in memory
gives, byte for byte; crate point caches saved batch by batch hold the same samples; memory stays with the batch."""

from __future__ import annotations

import errno
import gc
import tracemalloc
import warnings

import numpy as np
import pytest
from conftest import SHARED_ASSETS
from gltf_validator import errors, validate

from dqtool.bake.morph import bake, spooled_bake
from dqtool.bake.sampling import BakeOptions
from dqtool.io import files
from dqtool.io.gltf import accessors
from fixtures.rigs import bent_cylinder, random_rig

CESIUM = SHARED_ASSETS / "gltf" / "CesiumMan" / "CesiumMan.glb"


def _two_primitive_rig():
    """A rig with two skinned primitives (each its own track and spool), normals on one only."""
    asset = random_rig(seed=4, vertices=400, frames=7)
    mesh = asset.meshes[0]
    second = __import__("copy").deepcopy(mesh.primitives[0])
    second.positions = second.positions + 0.5
    second.normals = None
    mesh.primitives.append(second)
    return asset


@pytest.mark.parametrize("mode", ["full", "corrective"])
@pytest.mark.parametrize(("sparse", "quantize"), [(True, False), (False, False), (True, True)])
@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_spooled_targets_give_the_held_file_byte_for_byte(tmp_path, mode, sparse, quantize, suffix):
    asset = _two_primitive_rig()
    options = BakeOptions(fps=24.0, animations=[0], mode=mode, batch_frames=2)
    held = tmp_path / "held" / f"out{suffix}"
    streamed = tmp_path / "streamed" / f"out{suffix}"
    held.parent.mkdir()
    streamed.parent.mkdir()
    baked, summary = bake(asset, options)
    files.save(baked, held, sparse=sparse, quantize_targets=quantize)
    with spooled_bake(asset, options, streamed, quantize=quantize, sparse=sparse) as (spooled, streamed_summary):
        files.save(spooled, streamed, sparse=sparse, quantize_targets=quantize)
    assert streamed.read_bytes() == held.read_bytes()
    if suffix == ".gltf":
        assert streamed.with_suffix(".bin").read_bytes() == held.with_suffix(".bin").read_bytes()
    assert streamed_summary.zero_delta_share == summary.zero_delta_share
    assert sorted(p.name for p in streamed.parent.iterdir()) == sorted(p.name for p in held.parent.iterdir())


@pytest.mark.parametrize("mode", ["full", "corrective"])
def test_the_compiled_delta_pass_gives_the_held_file_byte_for_byte(tmp_path, monkeypatch, mode):
    """On the kernels a spooled bake casts its deltas and finds their non-zero rows and extremes in one compiled
    pass (dqtool.skinning.kernels.delta_kernel); the file is the one numpy's separate passes give."""
    from dqtool.skinning import accel

    if not (accel.available() and accel.loadable()):
        pytest.skip("numba is not installed")
    monkeypatch.setenv(accel.ENV, "numba")
    asset = _two_primitive_rig()
    options = BakeOptions(fps=24.0, animations=[0], mode=mode, batch_frames=3)
    held, streamed = tmp_path / "held.glb", tmp_path / "streamed.glb"
    files.save(bake(asset, options)[0], held)
    with spooled_bake(asset, options, streamed) as (spooled, _):
        files.save(spooled, streamed)
    assert streamed.read_bytes() == held.read_bytes()


def test_a_spooled_cesium_man_bake_is_validator_clean(tmp_path):
    out = tmp_path / "cesium.glb"
    asset = files.load(CESIUM)
    with spooled_bake(asset, BakeOptions(animations=[0], mode="corrective", batch_frames=7), out) as (baked, _):
        files.save(baked, out)
    assert errors(validate(out)) == []


def test_the_kernel_copy_and_its_fallbacks_give_the_same_bytes(tmp_path, monkeypatch):
    """copy_file_range, then sendfile, then a plain read and write, whichever the file system allows."""
    asset = random_rig(seed=1, vertices=300, frames=5)
    options = BakeOptions(fps=24.0, animations=[0], batch_frames=3)
    outputs = []

    def unsupported(*_):
        raise OSError(errno.EXDEV, "cross-device")

    for refused in ([], ["_copy_file_range"], ["_copy_file_range", "_sendfile"]):
        for name in refused:
            monkeypatch.setattr(accessors, name, unsupported)
        out = tmp_path / f"out{len(refused)}.glb"
        with spooled_bake(asset, options, out) as (baked, _):
            files.save(baked, out)
        outputs.append(out.read_bytes())
    assert outputs[0] == outputs[1] == outputs[2]


def test_a_non_finite_delta_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    from dqtool.bake import morph

    asset = random_rig(seed=2, vertices=200, frames=5)
    real = morph.corrective_deltas

    def poisoned(*args, **kwargs):
        positions, normals, count = real(*args, **kwargs)
        positions[0, 3] = np.nan
        return positions, normals, count

    monkeypatch.setattr(morph, "corrective_deltas", poisoned)
    out = tmp_path / "out.glb"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(morph.InputError, match="target 0 POSITION holds NaN or infinity"):
            with spooled_bake(asset, BakeOptions(fps=24.0, animations=[0], mode="corrective"), out) as (baked, _):
                files.save(baked, out)
        gc.collect()
    assert not [w for w in caught if issubclass(w.category, ResourceWarning)]  # the spools were closed
    assert list(tmp_path.iterdir()) == []  # the spool has no name; nothing is left


def test_a_spooled_bake_holds_a_batch_not_the_clip(tmp_path):
    """Traced memory of a bake and its write: the clip's targets would be 60 MB; a spooled bake holds far less, and
    four times the frames cost it no more than a small margin."""
    peaks = []
    for frames in (61, 241):
        asset = bent_cylinder(rings=160, segments=64, frames=frames)
        for channel in asset.animations[0].channels:
            channel.times = channel.times * ((frames - 1) / 60.0)
        out = tmp_path / f"out{frames}.glb"
        tracemalloc.start()
        with spooled_bake(asset, BakeOptions(fps=60.0, animations=[0], batch_frames=8), out) as (baked, _):
            files.save(baked, out)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    clip = 241 * 10_306 * 24
    assert peaks[1] < clip / 4
    assert peaks[1] < peaks[0] * 1.15


def test_max_memory_bounds_the_batch(monkeypatch):
    import dataclasses

    from dqtool.bake import sampling
    from dqtool.errors import InputError
    from dqtool.skinning import accel

    monkeypatch.setenv(accel.ENV, "numpy")  # numpy's batch costs 400 bytes a vertex-frame

    asset = bent_cylinder(rings=40, segments=16, frames=9)
    options = BakeOptions(fps=24.0, animations=[0])
    free = sampling.frames_per_batch(asset, options, 25)
    vertices = 41 * 16 + 2
    bounded = dataclasses.replace(options, memory_ceiling=8 * vertices * 400)
    assert sampling.frames_per_batch(asset, bounded, 25) == 4 < free
    with pytest.raises(InputError, match="baking one frame of 658 vertices needs about"):
        sampling.frames_per_batch(asset, dataclasses.replace(options, memory_ceiling=vertices * 100), 25)
