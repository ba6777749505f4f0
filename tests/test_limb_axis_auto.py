"""The compensating methods detect the limb axis per skin by default (``axis=auto``) and say which they used."""

from __future__ import annotations

import numpy as np
from conftest import SHARED_ASSETS

from dqtool.io.files import save
from dqtool.skinning.pipeline import pose_asset
from fixtures.rigs import bent_cylinder


def test_auto_finds_an_x_rigs_axis_and_matches_giving_it():
    rig = bent_cylinder(axis="+x")
    for method in ("dqs-bc", "dqs-bcx"):
        auto = pose_asset(rig, method, 0, [1.0])[0]
        given = pose_asset(rig, method, 0, [1.0], {"axis": "+x"})[0].deformed.positions
        wrong = pose_asset(rig, method, 0, [1.0], {"axis": "+y"})[0].deformed.positions
        np.testing.assert_array_equal(auto.deformed.positions, given)
        assert np.abs(wrong - given).max() > 1e-3, method
        assert auto.deformed.stats["axis"] == "+x" and auto.deformed.stats["axis_detected"]


def test_pose_and_bake_say_the_axis_and_warn_without_a_clear_one(run_cli, tmp_path):
    save(bent_cylinder(axis="+x"), tmp_path / "x.glb")
    code, _, err = run_cli("pose", tmp_path / "x.glb", "--time", "1", "-o", tmp_path / "x.npy")
    assert code == 0 and "limb axis +x (detected)" in err and "warning" not in err
    code, _, err = run_cli("bake", tmp_path / "x.glb", "-o", tmp_path / "baked.glb")
    assert code == 0 and "limb axis +x (detected)" in err
    code, _, err = run_cli("pose", tmp_path / "x.glb", "--time", "1", "--axis", "+x", "-o", tmp_path / "x.npy")
    assert code == 0 and "limb axis +x" in err and "detected" not in err
    cesium = SHARED_ASSETS / "gltf" / "CesiumMan" / "CesiumMan.glb"  # its joint frames follow no one axis
    code, _, err = run_cli("pose", cesium, "--time", "0.5", "-o", tmp_path / "c.npy")
    assert code == 0 and "no clear limb axis" in err and "pass --axis" in err
