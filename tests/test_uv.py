"""``dqtool uv``: xatlas atlases that leave the deformation exactly as it was."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import GLTF_ASSETS, USD_ASSETS, asset_id
from gltf_validator import errors, validate_many, validator_available

from dqtool import uv
from dqtool.animation import model_size
from dqtool.io import files
from dqtool.model import Asset
from dqtool.skinning.pipeline import attach_radii, pose_asset

METHODS = ("lbs", "dqs", "dqs-bc")


def overlapping_pixels(texcoords: np.ndarray, triangles: np.ndarray, grid: int = 512) -> tuple[int, int]:
    """``(pixels covered by two or more triangle interiors, pixels covered)`` on a ``grid``² raster of [0, 1]².

    Pixel centres strictly inside a triangle (every barycentric coordinate above 1e-6) count; triangles of one
    chart share only edges, and xatlas pads charts apart, so any pixel counted twice is an overlap.
    """
    corners = texcoords[triangles].astype(np.float64) * grid  # (T, 3, 2) in pixels
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    keep = np.abs(area) > 1e-12
    a, b, c, area, corners = a[keep], b[keep], c[keep], area[keep], corners[keep]
    low = np.clip(np.floor(corners.min(axis=1)).astype(np.int64), 0, grid - 1)
    high = np.clip(np.ceil(corners.max(axis=1)).astype(np.int64), 0, grid - 1)
    width, height = (high - low + 1).T
    count = width * height  # every pixel of each triangle's bounding box, one candidate each
    owner = np.repeat(np.arange(len(count)), count)
    local = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    px = low[owner, 0] + local // height[owner]
    py = low[owner, 1] + local % height[owner]
    p = np.stack([px + 0.5, py + 0.5], axis=1)
    pa, pb, pc, s = a[owner], b[owner], c[owner], area[owner]

    def edge(u, v):
        return ((v[:, 0] - u[:, 0]) * (p[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (p[:, 0] - u[:, 0])) / s

    inside = (edge(pb, pc) > 1e-6) & (edge(pc, pa) > 1e-6) & (edge(pa, pb) > 1e-6)
    counts = np.bincount((px * grid + py)[inside], minlength=grid * grid)
    return int((counts > 1).sum()), int((counts > 0).sum())


def check_atlas(asset: Asset, report: uv.UnwrapReport) -> None:
    for line in report.primitives:
        primitive = asset.meshes[line.mesh].primitives[line.primitive]
        texcoords = primitive.texcoords[line.texcoord_set]
        assert np.all(np.isfinite(texcoords)) and texcoords.min() >= 0 and texcoords.max() <= 1, line.line()
        overlaps, covered = overlapping_pixels(texcoords, primitive.triangles())
        assert overlaps == 0 and covered > 0, (line.line(), overlaps, covered)


def key_times(asset: Asset) -> list[tuple[int | None, np.ndarray]]:
    """Per animation, every key time of its channels; the rest pose when there is none."""
    if not asset.animations:
        return [(None, np.zeros(1))]
    out = []
    for index, animation in enumerate(asset.animations):
        times = np.unique(np.concatenate([c.times for c in animation.channels] or [np.zeros(1)]))
        out.append((index, times))
    return out


def assert_poses_unchanged(source: Asset, unwrapped: Asset, report: uv.UnwrapReport) -> None:
    """At every key time, each output vertex posed with every method equals its source vertex posed."""
    tolerance = 1e-6 * model_size(source)
    mappings = {(r.mesh, r.primitive): r.mapping for r in report.primitives}
    for animation, times in key_times(source):
        for method in METHODS:
            before = pose_asset(source, method, animation, times)
            after = pose_asset(unwrapped, method, animation, times)
            assert len(before) == len(after)
            for old, new in zip(before, after):
                mapping = mappings.get((old.instance.mesh, old.primitive_index))
                expected = old.deformed.positions if mapping is None else old.deformed.positions[:, mapping]
                assert new.deformed.positions.shape == expected.shape
                error = np.abs(new.deformed.positions - expected).max(initial=0)
                assert error <= tolerance, (method, animation, error, tolerance)
                if old.deformed.normals is not None:
                    normals = old.deformed.normals if mapping is None else old.deformed.normals[:, mapping]
                    np.testing.assert_allclose(new.deformed.normals, normals, atol=1e-5)


def assert_attributes_carried(source: Asset, unwrapped: Asset, report: uv.UnwrapReport) -> None:
    for line in report.primitives:
        old = source.meshes[line.mesh].primitives[line.primitive]
        new = unwrapped.meshes[line.mesh].primitives[line.primitive]
        m = line.mapping
        assert new.vertex_count == len(m) == line.vertices_after and m.max() < old.vertex_count
        np.testing.assert_array_equal(new.positions, old.positions[m])
        for name in ("normals", "tangents", "joints", "weights"):
            if getattr(old, name) is not None:
                np.testing.assert_allclose(getattr(new, name), getattr(old, name)[m], atol=1e-7)
        kept_sets = [k for k in range(len(old.texcoords)) if k != line.texcoord_set]
        for k in kept_sets:
            np.testing.assert_allclose(new.texcoords[k], old.texcoords[k][m], atol=1e-7)
        for old_color, new_color in zip(old.colors, new.colors, strict=True):
            np.testing.assert_allclose(new_color, old_color[m], atol=1e-7)
        assert len(new.targets) == len(old.targets)
        for old_target, new_target in zip(old.targets, new.targets):
            assert set(old_target) == set(new_target)
            for key in old_target:
                np.testing.assert_allclose(new_target[key], old_target[key][m], atol=1e-7)
        assert set(new.attributes) == set(old.attributes)
        for key in old.attributes:
            np.testing.assert_allclose(new.attributes[key], old.attributes[key][m], atol=1e-7)
        assert new.mode == 4 and new.material == old.material
        np.testing.assert_array_equal(new.triangles().shape, (line.triangles, 3))


@pytest.fixture(scope="module")
def unwrapped_shared(tmp_path_factory):
    """Every shared glTF asset with --force, written and read back: (source, read back, report, path)."""
    folder = tmp_path_factory.mktemp("uv")
    out = {}
    for path in GLTF_ASSETS:
        source = files.load(path)
        unwrapped, report = uv.unwrap(source, force=True)
        written = folder / f"{asset_id(path)}.glb"
        files.save(unwrapped, written)
        out[asset_id(path)] = (source, files.load(written), report, written)
    return out


@pytest.mark.parametrize("path", GLTF_ASSETS, ids=asset_id)
def test_shared_asset_gets_atlas_and_poses_as_before(unwrapped_shared, path):
    source, unwrapped, report, _ = unwrapped_shared[asset_id(path)]
    assert report.primitives and not report.kept
    assert len(report.primitives) == sum(len(m.primitives) for m in source.meshes)
    check_atlas(unwrapped, report)
    assert_attributes_carried(source, unwrapped, report)
    assert_poses_unchanged(source, unwrapped, report)
    assert len(unwrapped.animations) == len(source.animations) and len(unwrapped.skins) == len(source.skins)


@pytest.mark.skipif(not validator_available(), reason="gltf-validator not installed (npm install)")
def test_outputs_pass_validator(unwrapped_shared):
    paths = [entry[3] for entry in unwrapped_shared.values()]
    for path, report in zip(paths, validate_many(paths)):
        # the Kenney asset references a texture file that is not shipped: that IO_ERROR is the only one allowed
        assert [e for e in errors(report) if not e.startswith("IO_ERROR")] == [], path


def with_morph_target_and_custom_attribute(asset: Asset) -> Asset:
    """The asset with joint radii, a custom ``_FOO`` (N, 2) attribute and a half-weighted morph target."""
    attach_radii(asset)
    rng = np.random.default_rng(7)
    size = model_size(asset)
    meshes = []
    for mesh in asset.meshes:
        primitives = []
        for primitive in mesh.primitives:
            n = primitive.vertex_count
            primitive.attributes["_FOO"] = rng.random((n, 2)).astype(np.float32)
            primitive.targets = [{"POSITION": (rng.normal(size=(n, 3)) * 0.01 * size).astype(np.float32)}]
            primitives.append(primitive)
        meshes.append(dataclasses.replace(mesh, primitives=primitives, weights=np.array([0.5])))
    asset.meshes = meshes
    return asset


def test_morph_targets_and_custom_attributes_carried(tmp_path):
    path = next(p for p in GLTF_ASSETS if asset_id(p) == "RiggedSimple")
    source = with_morph_target_and_custom_attribute(files.load(path))
    unwrapped, report = uv.unwrap(source)
    assert [r.texcoord_set for r in report.primitives] == [0]
    files.save(unwrapped, tmp_path / "morphed.glb")
    back = files.load(tmp_path / "morphed.glb")
    assert_attributes_carried(source, back, report)
    assert_poses_unchanged(source, back, report)
    check_atlas(back, report)


def test_arm_template_unwraps():
    from dqtool.individualize.templates import TEMPLATES

    source = TEMPLATES["arm"]()
    kept, report = uv.unwrap(source)
    assert not report.primitives and report.kept  # the template has texture coordinates already
    unwrapped, report = uv.unwrap(source, force=True, texcoord_set=0)
    assert [r.texcoord_set for r in report.primitives] == [0]
    check_atlas(unwrapped, report)
    assert_attributes_carried(source, unwrapped, report)
    assert_poses_unchanged(source, unwrapped, report)


def test_cli_writes_first_free_set_and_summary(run_cli, tmp_path):
    path = next(p for p in GLTF_ASSETS if asset_id(p) == "CesiumMan")
    code, _, stderr = run_cli("uv", path, "--force", "-o", tmp_path / "out.gltf", "--resolution", "512")
    assert code == 0, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "TEXCOORD_1" in lines[0] and "vertices (+" in lines[0] and "charts" in lines[0]
    back = files.load(tmp_path / "out.gltf")
    assert len(back.meshes[0].primitives[0].texcoords) == 2
    code, _, stderr = run_cli("uv", path, "-o", tmp_path / "kept.glb")
    assert code == 0 and "kept as they were" in stderr
    code, _, stderr = run_cli("uv", path, "--set", "3", "-o", tmp_path / "gap.glb")
    assert code == 0  # nothing to unwrap without --force
    code, _, stderr = run_cli("uv", path, "--force", "--set", "3", "-o", tmp_path / "gap2.glb")
    assert code == 2 and "TEXCOORD_3 would leave a gap" in stderr and not (tmp_path / "gap2.glb").exists()


def test_cli_usd_output(run_cli, tmp_path):
    pytest.importorskip("pxr")
    path = next(p for p in GLTF_ASSETS if asset_id(p) == "RiggedSimple")
    code, _, stderr = run_cli("uv", path, "-o", tmp_path / "out.usda")
    assert code == 0, stderr
    assert "primvars:st" not in stderr and "texCoord2f[] primvars:st" in (tmp_path / "out.usda").read_text()
    back = files.load(tmp_path / "out.usda")
    primitive = back.meshes[0].primitives[0]
    assert len(primitive.texcoords) == 1 and primitive.texcoords[0].min() >= 0 and primitive.texcoords[0].max() <= 1


@pytest.mark.skipif(not USD_ASSETS, reason="no shared USD assets")
def test_usd_input_unwraps_and_poses_as_before(tmp_path):
    pytest.importorskip("pxr")
    path = next(p for p in USD_ASSETS if p.name.endswith("skinnedArm.usda"))
    source = files.load(path)
    unwrapped, report = uv.unwrap(source, force=True)
    files.save(unwrapped, tmp_path / "arm.usda")
    back = files.load(tmp_path / "arm.usda")
    check_atlas(back, report)
    assert_poses_unchanged(source, back, report)


def degenerate_asset(mode: int = 4) -> Asset:
    """SimpleSkin with every triangle's corners collinear (or with the primitive turned into points)."""
    path = next(p for p in GLTF_ASSETS if asset_id(p) == "SimpleSkin")
    asset = files.load(path)
    primitive = asset.meshes[0].primitives[0]
    if mode == 4:
        primitive.positions = primitive.positions.copy()
        primitive.positions[:, 1:] = 0.0  # every vertex on the x axis
    primitive.mode = mode
    return asset


@pytest.mark.parametrize("mode, message", [(4, "triangles are degenerate"), (0, "has no triangles")])
def test_unwrappable_mesh_is_one_line_error(run_cli, tmp_path, mode, message):
    files.save(degenerate_asset(mode), tmp_path / "flat.glb")
    code, _, stderr = run_cli("uv", tmp_path / "flat.glb", "-o", tmp_path / "out.glb")
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "mesh 0 primitive 0 cannot be unwrapped" in lines[0] and message in lines[0]
    assert not (tmp_path / "out.glb").exists()


def test_overlap_check_sees_overlap():
    texcoords = np.array([[0.1, 0.1], [0.6, 0.1], [0.1, 0.6], [0.2, 0.2], [0.7, 0.2], [0.2, 0.7]], np.float32)
    overlaps, covered = overlapping_pixels(texcoords, np.array([[0, 1, 2], [3, 4, 5]]))
    assert overlaps > 1000 and covered > overlaps
    overlaps, _ = overlapping_pixels(texcoords, np.array([[0, 1, 2], [1, 2, 4]]))  # sharing an edge only
    assert overlaps == 0


def test_bake_unwrap_is_a_step(run_cli, tmp_path):
    path = next(p for p in GLTF_ASSETS if asset_id(p) == "RiggedSimple")
    code, _, stderr = run_cli("bake", path, "--unwrap", "--mode", "corrective", "-o", tmp_path / "baked.glb")
    assert code == 0, stderr
    assert "TEXCOORD_0" in stderr and "charts" in stderr
    primitive = files.load(tmp_path / "baked.glb").meshes[0].primitives[0]
    assert len(primitive.texcoords) == 1 and primitive.targets
    assert primitive.texcoords[0].min() >= 0 and primitive.texcoords[0].max() <= 1
    if validator_available():
        assert errors(validate_many([tmp_path / "baked.glb"])[0]) == []


def test_individualize_unwrap_is_a_step(run_cli, tmp_path):
    from test_individualize import BOX_ARM_PROFILE
    from test_individualize_cli import ALLOW, MEASUREMENTS

    from fixtures.rigs import simple_arm

    arm = simple_arm()
    for mesh in arm.meshes:
        for primitive in mesh.primitives:
            primitive.texcoords = []
    files.save(arm, tmp_path / "arm.glb")
    (tmp_path / "boxarm.yaml").write_text(BOX_ARM_PROFILE)
    (tmp_path / "patient.yaml").write_text(MEASUREMENTS)
    code, _, stderr = run_cli(
        "individualize",
        tmp_path / "arm.glb",
        tmp_path / "patient.yaml",
        "-o",
        tmp_path / "twin.glb",
        "--unwrap",
        *ALLOW,
    )
    assert code == 0, stderr
    assert "TEXCOORD_0" in stderr
    twin = files.load(tmp_path / "twin.glb")
    assert all(len(p.texcoords) == 1 for m in twin.meshes for p in m.primitives)


@pytest.mark.parametrize("mode", [5, 6])
def test_strips_and_fans_become_triangle_lists(mode):
    path = next(p for p in GLTF_ASSETS if asset_id(p) == "SimpleSkin")
    source = files.load(path)
    primitive = source.meshes[0].primitives[0]
    primitive.indices = np.arange(10) if mode == 5 else np.array([0, 1, 3, 5, 7, 9, 8, 6, 4, 2])
    primitive.mode = mode
    unwrapped, report = uv.unwrap(source)
    new = unwrapped.meshes[0].primitives[0]
    assert new.mode == 4 and report.primitives[0].triangles == len(primitive.triangles()) == 8
    np.testing.assert_array_equal(report.primitives[0].mapping[new.triangles()], primitive.triangles())
    check_atlas(unwrapped, report)
    assert_poses_unchanged(source, unwrapped, report)
