"""``dqtool radii`` stores joint radii that dqs-bc then uses instead of computing them."""

from __future__ import annotations

import numpy as np

from dqtool.io.gltf import read_gltf, write_gltf
from dqtool.skinning.pipeline import RADIUS_ATTRIBUTE, pose_asset
from fixtures.rigs import bent_cylinder


def test_radii_are_stored_and_used(tmp_path, run_cli):
    source = tmp_path / "cylinder.glb"
    write_gltf(bent_cylinder(radius=0.5, rings=20, segments=8), source)
    out = tmp_path / "with-radii.glb"
    code, _, err = run_cli("radii", source, "-o", out)
    assert code == 0 and RADIUS_ATTRIBUTE in err
    stored = read_gltf(out)
    radii = stored.meshes[0].primitives[0].attributes[RADIUS_ATTRIBUTE]
    side = np.abs(np.hypot(*stored.meshes[0].primitives[0].positions[:, [0, 2]].T) - 0.5) < 1e-6
    np.testing.assert_allclose(radii[side], 0.5, atol=1e-5)  # the cylinder's radius, off the end caps
    computed = pose_asset(read_gltf(source), "dqs-bc", 0, [1.0])[0].deformed.positions
    from_stored = pose_asset(stored, "dqs-bc", 0, [1.0])[0].deformed.positions
    np.testing.assert_allclose(from_stored, computed, atol=1e-6)
    stored.meshes[0].primitives[0].attributes[RADIUS_ATTRIBUTE] = radii * 2  # proof the stored values are read
    doubled = pose_asset(stored, "dqs-bc", 0, [1.0])[0].deformed.positions
    assert np.abs(doubled - computed).max() > 1e-3


def test_radii_refuses_an_asset_without_skin_and_leaves_no_output(tmp_path, run_cli):
    source = tmp_path / "cylinder.glb"
    write_gltf(bent_cylinder(rings=10, segments=6), source)
    static = tmp_path / "static.glb"
    run_cli("pose", source, "--time", "0", "-o", static)
    code, _, err = run_cli("radii", static, "-o", tmp_path / "r.glb")
    assert code == 2 and "no skinned mesh" in err
    assert not (tmp_path / "r.glb").exists()
