"""``validate --fix``: every repair keeps lbs, dqs and dqs-bc poses (influence limiting: within what it reports),
on the shared assets, the Mixamo fixture and broken variants of the fixture rigs; the CLI writes, diffs, refuses."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from broken_rigs import shuffled_joints
from conftest import GLTF_ASSETS, SHARED_ASSETS, asset_id

from dqtool.io.files import load
from dqtool.model import model_size
from dqtool.rig.fix import RENORMALISE_TOLERANCE, drop_zero_weights, fix_asset, limit_influences, pose_change
from dqtool.rig.rules import all_rules
from dqtool.rig.validate import validate
from fixtures.mixamo import mixamo_character
from fixtures.rigs import bent_cylinder, random_rig

BUILTIN = {rule.code: rule for rule in all_rules()}
EXACT = 1e-6  # of the model size
CESIUM_MAN = SHARED_ASSETS / "gltf" / "CesiumMan" / "CesiumMan.glb"
RIGGED_FIGURE = SHARED_ASSETS / "gltf" / "RiggedFigure" / "RiggedFigure.glb"


def codes(asset, select: str) -> set[str]:
    return {f.code for f in validate(asset, rules=BUILTIN, select=select).findings}


def eight_influences(seed: int = 0):
    """``random_rig`` with 8 influences per vertex (distinct joints, random weights summing to 1)."""
    asset = copy.deepcopy(random_rig())
    primitive = asset.meshes[0].primitives[0]
    rng = np.random.default_rng(seed)
    count = len(asset.skins[0].joints)
    primitive.joints = np.argsort(rng.random((primitive.vertex_count, count)), axis=1)[:, :8].astype(np.int64)
    weights = rng.random((primitive.vertex_count, 8)) ** 3
    primitive.weights = (weights / weights.sum(axis=1, keepdims=True)).astype(np.float32)
    return asset


def assert_poses_kept(before, after, within: dict[str, float] | None = None):
    """lbs, dqs and dqs-bc at rest and every key time: within EXACT (or ``within[method]``) of the model size,
    measured here independently of what fix_asset reported."""
    measured = pose_change(before, after)
    assert set(measured) == {"lbs", "dqs", "dqs-bc"}
    for method, share in measured.items():
        bound = EXACT if within is None else within[method] * (1 + 1e-9) + 1e-12
        assert share <= bound, f"{method} moved by {share:.3g} of the model size"


@pytest.mark.parametrize("name", ["CesiumMan", "RiggedFigure", "mixamo", "shuffled-mixamo", "shuffled-random"])
def test_fix_leaves_no_order_finding_and_every_pose(name):
    asset = {
        "CesiumMan": lambda: load(CESIUM_MAN),
        "RiggedFigure": lambda: load(RIGGED_FIGURE),
        "mixamo": mixamo_character,
        "shuffled-mixamo": lambda: shuffled_joints(mixamo_character()),
        "shuffled-random": lambda: shuffled_joints(random_rig()),
    }[name]()
    result = fix_asset(asset)
    assert codes(result.asset, "DQ001,DQ002") == set()
    assert_poses_kept(asset, result.asset)
    assert all(share <= EXACT for share in result.pose_change.values())
    if codes(asset, "DQ001,DQ002"):
        assert {c.code for c in result.changes} == {"DQ001"}


def test_fix_parents_first_order_answers_dq002_only():
    asset = shuffled_joints(random_rig())
    result = fix_asset(asset, order="parents-first")
    assert codes(result.asset, "DQ002") == set()
    assert {c.code for c in result.changes} == {"DQ002"}
    assert_poses_kept(asset, result.asset)


def test_fix_renormalises_sums_within_the_tolerance_only():
    asset = copy.deepcopy(bent_cylinder())
    weights = asset.meshes[0].primitives[0].weights
    weights[:10] *= np.float32(1.005)  # rounding-sized: repaired
    weights[10:20] *= np.float32(0.8)  # wrong weights: left for the DCC tool
    result = fix_asset(asset)
    fixed = result.asset.meshes[0].primitives[0].weights.astype(np.float64).sum(axis=1)
    assert np.allclose(fixed[:10], 1.0, atol=1e-6)
    assert np.allclose(fixed[10:20], 0.8, atol=1e-6)
    [change] = [c for c in result.changes if c.code == "DQ004"]
    assert change.data["vertices"] == 10 and change.data["max_sum_error"] <= RENORMALISE_TOLERANCE
    # DQS and dqs-bc normalise the blend of a rigid skin; linear skinning moves by the sums' error, reported and
    # measured alike.
    assert result.pose_change["dqs"] <= EXACT and result.pose_change["dqs-bc"] <= EXACT
    assert 1e-4 < result.pose_change["lbs"] < 0.01
    assert_poses_kept(asset, result.asset, within=result.pose_change)


def test_renormalising_a_scaled_skin_reports_the_dqs_change_too():
    asset = copy.deepcopy(mixamo_character())  # its armature is scaled 0.01: DQS blends the stretch by the weights
    asset.meshes[0].primitives[0].weights[:10] *= np.float32(1.005)
    result = fix_asset(asset)
    assert result.pose_change["dqs"] > EXACT
    assert_poses_kept(asset, result.asset, within=result.pose_change)


def test_fix_limits_eight_influences_and_reports_the_pose_change():
    asset = eight_influences()
    assert codes(asset, "DQ009") == {"DQ009"}
    result = fix_asset(asset, max_influences=4)
    primitive = result.asset.meshes[0].primitives[0]
    assert primitive.weights.shape[1] == 4, "the emptied JOINTS_1/WEIGHTS_1 set is dropped"
    assert np.allclose(primitive.weights.astype(np.float64).sum(axis=1), 1.0, atol=1e-6)
    assert "DQ009" in {c.code for c in result.changes}
    assert all(share > EXACT for share in result.pose_change.values()), result.pose_change
    assert_poses_kept(asset, result.asset, within=result.pose_change)
    # the kept influences are each vertex's four largest
    before = asset.meshes[0].primitives[0]
    largest = np.sort(before.weights, axis=1)[:, -4:]
    kept = np.sort(primitive.weights / primitive.weights.sum(axis=1, keepdims=True), axis=1)
    assert np.allclose(kept, largest / largest.sum(axis=1, keepdims=True), atol=1e-6)


def test_zero_weights_out_of_the_skin_point_at_joint_zero_and_empty_sets_go():
    joints = np.array([[1, 9, 2, 3, 7, 8, 0, 0], [4, 5, 0, 0, 99, 0, 0, 0]])
    weights = np.array([[0.5, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0], [0.2, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5]])
    out_joints, out_weights, cleared, removed = drop_zero_weights(joints, weights, joint_count=9)
    assert cleared == 2 and removed == 4  # joint 9 and joint 99 name no joint of a 9-joint skin
    assert out_joints.tolist() == [[1, 2, 0, 3], [4, 5, 0, 0]]
    assert out_weights.tolist() == [[0.5, 0.5, 0.0, 0.0], [0.2, 0.3, 0.5, 0.0]]


def test_limit_influences_keeps_the_earlier_slot_on_a_tie():
    weights = np.array([[0.25, 0.25, 0.25, 0.25]])
    limited, dropped = limit_influences(weights, 2)
    assert limited.tolist() == [True] and dropped == 0.25
    assert weights.tolist() == [[0.5, 0.5, 0.0, 0.0]]


def test_fix_writes_out_validates_it_and_says_what_changed(tmp_path, run_cli):
    out = tmp_path / "out.glb"
    code, stdout, stderr = run_cli("validate", CESIUM_MAN, "--fix", "-o", out, "--isolated", "--format", "json")
    assert out.exists()
    report = json.loads(stdout)
    assert report["source"] == str(out)
    assert not [f for f in report["findings"] if f["code"] in ("DQ001", "DQ002")]
    assert report["fixes"]["changes"][0]["code"] == "DQ001"
    assert "fixed DQ001: skin 0: 17 of 19 joints moved into depth order" in stderr
    assert "largest pose change" in stderr
    assert code == report["exit_code"]
    assert_poses_kept(load(CESIUM_MAN), load(out))


def test_fix_in_place_replaces_the_input_and_diff_writes_nothing(tmp_path, run_cli):
    target = tmp_path / "CesiumMan.glb"
    target.write_bytes(CESIUM_MAN.read_bytes())
    code, stdout, _ = run_cli("validate", target, "--diff", "--isolated")
    assert code == 1 and "would fix DQ001" in stdout
    assert target.read_bytes() == CESIUM_MAN.read_bytes()
    run_cli("validate", target, "--fix", "--fix-in-place", "--isolated")
    assert codes(load(target), "DQ001,DQ002") == set()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["CesiumMan.glb"], "no temporary file is left"
    code, stdout, _ = run_cli("validate", target, "--diff", "--isolated")
    assert code == 0 and "nothing to fix" in stdout
    stamp = target.stat().st_mtime_ns
    code, _, stderr = run_cli("validate", target, "--fix", "--fix-in-place", "--isolated")
    assert "nothing to fix" in stderr and target.stat().st_mtime_ns == stamp, "an input with nothing to fix is left"


@pytest.mark.parametrize(
    "args, message",
    [
        (["--fix"], "--fix needs -o OUT or --fix-in-place"),
        (["--fix", "-o", "OUT", "--fix-in-place"], "--fix needs -o OUT or --fix-in-place"),
        (["-o", "OUT"], "-o and --fix-in-place go with --fix"),
        (["--fix", "-o", "OUT", "--max-influences", "0"], "--max-influences"),
    ],
)
def test_fix_usage_errors(args, message, run_cli, tmp_path):
    args = [str(tmp_path / "out.glb") if a == "OUT" else a for a in args]
    code, _, stderr = run_cli("validate", CESIUM_MAN, *args)
    assert code == 2 and message in stderr
    assert not (tmp_path / "out.glb").exists()


def test_fix_keeps_the_model_size(tmp_path):
    asset = load(CESIUM_MAN)
    assert model_size(fix_asset(asset, measure=False).asset) == pytest.approx(model_size(asset))


def test_cli_max_influences_on_an_eight_influence_asset_reports_the_pose_change(tmp_path, run_cli):
    from dqtool.io.gltf import write_gltf

    source = tmp_path / "eight.glb"
    write_gltf(eight_influences(), source)
    out = tmp_path / "four.glb"
    code, stdout, stderr = run_cli(
        "validate", source, "--fix", "-o", out, "--isolated", "--target", "three", "--format", "json"
    )
    fixes = json.loads(stdout)["fixes"]
    assert [c["data"]["max_influences"] for c in fixes["changes"] if "max_influences" in c["data"]] == [4]
    assert "limited to 4 influences" in stderr and "largest pose change" in stderr
    assert all(share > EXACT for share in fixes["pose_change"].values())
    assert load(out).meshes[0].primitives[0].weights.shape[1] == 4
    assert not [f for f in json.loads(stdout)["findings"] if f["code"] == "DQ016"]
    assert_poses_kept(load(source), load(out), within=fixes["pose_change"])


def test_fixable_dq003_turns_the_frames_keeping_lbs_and_dqs(tmp_path, run_cli):
    (tmp_path / "dqtool.toml").write_text('[validate]\nfixable = ["DQ003"]\naxis = "+y"\n', encoding="utf-8")
    source = tmp_path / "CesiumMan.glb"
    source.write_bytes(CESIUM_MAN.read_bytes())
    out = tmp_path / "aligned.glb"
    code, stdout, stderr = run_cli("validate", source, "--fix", "-o", out, "--format", "json")
    report = json.loads(stdout)
    assert "fixed DQ003: 18 joint frames turned so that +y runs along the limb" in stderr
    assert not [f for f in report["findings"] if f["code"] in ("DQ001", "DQ002", "DQ003")]
    change = report["fixes"]["pose_change"]
    assert change["lbs"] <= EXACT and change["dqs"] <= EXACT
    assert change["dqs-bc"] > EXACT, "dqs-bc reads the joint frames: its change is reported"
    (tmp_path / "dqtool.toml").write_text('[validate]\nfixable = ["DQ005"]\n', encoding="utf-8")
    code, _, stderr = run_cli("validate", source, "--fix", "-o", tmp_path / "other.glb")
    assert code == 2 and "dqtool.toml:2: --fix has no repair for 'DQ005'" in stderr
    assert not (tmp_path / "other.glb").exists()


@pytest.mark.parametrize("path", GLTF_ASSETS, ids=asset_id)
def test_fix_on_every_shared_asset_keeps_every_pose(path):
    asset = load(path)
    result = fix_asset(asset)
    assert_poses_kept(asset, result.asset)
    if not result.not_fixed:
        assert codes(result.asset, "DQ001,DQ002") == set()
