"""Point caches written a batch of frames at a time are the caches written in one go; the batched extents and the
glTF accessors' reductions equal numpy's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import SHARED_ASSETS

from dqtool.io import files
from dqtool.io.gltf.accessors import column_extremes, nonzero_rows
from dqtool.io.usd.pointcache import _extents

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom  # noqa: E402

from dqtool.io.usd import CacheMesh, PointCacheWriter, StageSettings, write_point_cache  # noqa: E402

BAKE = SHARED_ASSETS / "usd" / "usd__usdSkel__testenv__testUsdSkelBakeSkinning__lbs.usda"


def samples(path) -> dict:
    stage = Usd.Stage.Open(str(path))
    out = {}
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh):
            mesh = UsdGeom.Mesh(prim)
            for attr in (mesh.GetPointsAttr(), mesh.GetExtentAttr(), mesh.GetNormalsAttr()):
                for code in attr.GetTimeSamples():
                    out[(str(prim.GetPath()), attr.GetName(), code)] = np.array(attr.Get(code))
    return out


@pytest.mark.parametrize("source", ["usd", "gltf"])
def test_batches_give_the_same_cache(tmp_path, source):
    from dqtool.skinning.pipeline import pose_asset

    path = BAKE if source == "usd" else SHARED_ASSETS / "gltf" / "RiggedSimple" / "RiggedSimple.glb"
    asset = files.load(path)
    times = np.linspace(asset.animations[0].start, asset.animations[0].end, 9)
    posed = pose_asset(asset, "dqs-bc", 0, times)
    meshes = [
        CacheMesh(
            f"{asset.meshes[p.instance.mesh].name}_{k}",
            asset.meshes[p.instance.mesh].primitives[p.primitive_index],
            p.deformed.positions,
            p.deformed.normals,
        )
        for k, p in enumerate(posed)
    ]
    whole = tmp_path / "whole.usda"
    write_point_cache(whole, StageSettings.for_asset(asset), meshes, times, 24.0)
    writer = PointCacheWriter(
        StageSettings.for_asset(asset),
        [dataclasses.replace(m, positions=None, normals=None) for m in meshes],
        times,
        24.0,
        normals=[m.normals is not None for m in meshes],
    )
    for frames in (slice(0, 4), slice(4, 5), slice(5, 9)):
        writer.write(
            frames,
            [m.positions[frames] for m in meshes],
            [None if m.normals is None else m.normals[frames] for m in meshes],
        )
    batched = tmp_path / "batched.usda"
    writer.finish(batched)
    a, b = samples(whole), samples(batched)
    assert a.keys() == b.keys() and len(a) >= 9
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])


@pytest.mark.parametrize("source", ["glb", "usdc"])
def test_a_crate_cache_saved_batch_by_batch_holds_the_samples_of_one_written_whole(tmp_path, source):
    from click.testing import CliRunner
    from pxr import Sdf

    from dqtool.cli.main import cli
    from fixtures.rigs import bent_cylinder

    rig = tmp_path / f"rig.{source}"
    files.save(bent_cylinder(rings=40, segments=16, frames=9), rig)
    runner = CliRunner()
    whole, batched = tmp_path / "whole.usdc", tmp_path / "batched.usdc"
    for out, extra in ((whole, []), (batched, ["--batch-frames", "4"])):
        result = runner.invoke(cli, ["bake", str(rig), "-o", str(out), "--fps", "24", *extra])
        assert result.exit_code == 0, result.output
    a, b = samples(whole), samples(batched)
    assert a.keys() == b.keys() and len(a) >= 3 * 25
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    texts = [tmp_path / "whole.usda", tmp_path / "batched.usda"]
    for layer, text in zip((whole, batched), texts):
        assert Sdf.Layer.FindOrOpen(str(layer)).Export(str(text))
    assert texts[0].read_text() == texts[1].read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [rig.name, whole.name, batched.name, *(t.name for t in texts)]
    )


@pytest.mark.parametrize("n", [0, 1, 15, 16, 17, 1000, 4099])
def test_batched_reductions_equal_numpys(n):
    rng = np.random.default_rng(n)
    points = rng.normal(size=(3, n, 3)).astype(np.float32)
    extents = _extents(points)
    if n:
        np.testing.assert_array_equal(extents[:, 0], points.min(axis=1))
        np.testing.assert_array_equal(extents[:, 1], points.max(axis=1))
        low, high = column_extremes(points[0])
        np.testing.assert_array_equal(low, points[0].min(axis=0))
        np.testing.assert_array_equal(high, points[0].max(axis=0))
    else:
        assert extents.shape == (3, 2, 3) and not extents.any()
    rows = points[0].copy()
    rows[::3] = 0.0
    np.testing.assert_array_equal(nonzero_rows(rows), np.any(rows != 0, axis=1))
