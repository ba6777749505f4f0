"""Big-structure inputs (issue 13, bounded work): every command finishes, with the right answer, on a skin of 60,000
joints as a chain and as a star, 200,000 unused nodes, 2**24 keys on one channel and 1,000 animations of 200
channels (``fixtures/big.py``), or refuses in one line.

Each command runs as its own process with a generous timeout: the timeout is a hang guard, not a timing assertion
(``benchmarks/big_inputs.py`` measures the times).
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from fixtures import big

HANG_GUARD_S = 120


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("big")
    return {
        "chain": big.chain_skin(folder),
        "star": big.star_skin(folder),
        "unused": big.unused_nodes(folder),
        "keys": big.many_keys(folder),
        "channels": big.many_channels(folder),
    }


def dqtool(*args) -> subprocess.CompletedProcess:
    """``python -m dqtool ARGS`` in a new process, killed (and the test failed) past HANG_GUARD_S seconds."""
    return subprocess.run(
        [sys.executable, "-m", "dqtool", *map(str, args)], capture_output=True, text=True, timeout=HANG_GUARD_S
    )


def test_the_key_times_are_2_to_the_24_increasing_float32_below_one_second():
    times = big.key_times(2**24)
    assert times.dtype == np.float32 and len(times) == 2**24
    assert times[0] == np.float32(0.25) and times[-1] < 1.0 and np.all(np.diff(times) > 0)


@pytest.mark.parametrize("shape", ["chain", "star"])
def test_inspect_shows_the_first_rows_and_counts_the_rest(inputs, shape):
    done = dqtool("inspect", inputs[shape])
    assert done.returncode == 0, done.stderr
    depth = 59_999 if shape == "chain" else 1
    assert f"60000 joints, root 'j0', depth {depth}" in done.stdout
    assert "... 59,800 more joints (--full lists them all, --format json too)" in done.stdout
    assert len(done.stdout.splitlines()) < 1000


def test_inspect_full_lists_every_joint(inputs):
    done = dqtool("inspect", inputs["star"], "--full")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert "59999\tj59999\t0\t1" in lines and "200\tj200\t0\t1" in lines
    assert not any("more joints" in line for line in lines)


def test_inspect_json_has_every_joint_with_its_parent_and_depth(inputs):
    done = dqtool("inspect", inputs["chain"], "--format", "json")
    assert done.returncode == 0, done.stderr
    skin = json.loads(done.stdout)["skins"][0]
    assert skin["joint_count"] == 60_000 and skin["max_depth"] == 59_999 and skin["roots"] == [0]
    assert [j["parent"] for j in skin["joints"][:3]] == [None, 0, 1]
    assert skin["joints"][-1] == {"name": "j59999", "node": 59_999, "parent": 59_998, "depth": 59_999}


@pytest.mark.parametrize("shape", ["chain", "star"])
def test_validate_finishes_and_finds_the_clean_skin_clean(inputs, shape):
    done = dqtool("validate", inputs[shape], "--format", "json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["findings"] == [], report["findings"][:3]


@pytest.mark.parametrize("shape", ["chain", "star"])
def test_align_finishes_and_leaves_an_aligned_skin_alone(inputs, shape, tmp_path):
    out = tmp_path / "aligned.glb"
    done = dqtool("align", inputs[shape], "-o", out, *(["--axis", "+y"] if shape == "chain" else []))
    assert done.returncode == 0, done.stderr
    if shape == "chain":
        assert "0 of 60000 joints re-oriented" in done.stderr
    assert out.stat().st_size > 0


def test_pose_and_reorder_on_a_star(inputs, tmp_path):
    done = dqtool("pose", inputs["star"], "--time", "0", "-o", tmp_path / "posed.npy")
    assert done.returncode == 0, done.stderr
    posed = np.load(tmp_path / "posed.npy")
    assert posed.shape == (big.MESH_VERTICES, 3) and np.isfinite(posed).all()
    done = dqtool("reorder", inputs["star"], "-o", tmp_path / "reordered.glb")
    assert done.returncode == 0, done.stderr
    assert "0 of 60000 joints moved" in done.stderr


def test_unused_nodes_cost_nothing_but_their_count(inputs, tmp_path):
    done = dqtool("inspect", inputs["unused"], "--format", "json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["skins"][0]["joint_count"] == 3
    done = dqtool("validate", inputs["unused"])
    assert done.returncode == 0, done.stderr
    done = dqtool("pose", inputs["unused"], "--time", "0.5", "-o", tmp_path / "posed.npy")
    assert done.returncode == 0, done.stderr


def test_two_to_the_24_keys_are_sampled_not_expanded(inputs, tmp_path):
    done = dqtool("inspect", inputs["keys"], "--format", "json")
    assert done.returncode == 0, done.stderr
    animation = json.loads(done.stdout)["animations"][0]
    times = big.key_times(2**24)
    assert animation["start"] == pytest.approx(float(times[0])) and animation["end"] == pytest.approx(float(times[-1]))
    done = dqtool("pose", inputs["keys"], "--time", "0.5", "-o", tmp_path / "posed.npy")
    assert done.returncode == 0, done.stderr
    assert np.isfinite(np.load(tmp_path / "posed.npy")).all()


def test_many_animations_and_channels(inputs, tmp_path):
    done = dqtool("inspect", inputs["channels"])
    assert done.returncode == 0, done.stderr
    assert "... 800 more animations" in done.stdout
    done = dqtool("inspect", inputs["channels"], "--format", "json")
    animations = json.loads(done.stdout)["animations"]
    assert len(animations) == 1000 and {a["channel_count"] for a in animations} == {200}
    done = dqtool("validate", inputs["channels"])
    assert done.returncode == 0, done.stderr
    done = dqtool("pose", inputs["channels"], "--animation", "999", "--time", "0.5", "-o", tmp_path / "posed.npy")
    assert done.returncode == 0, done.stderr


# --- the linear-time pieces, in process ----------------------------------------------------------------------------


def comb(teeth: int):
    """A chain of ``teeth`` plain nodes, each with one joint hanging off it: no joint is an ancestor of another,
    and each joint's walk up to the root is as long as its tooth's place in the chain (quadratic for a walk)."""
    from dqtool.model import Nodes, Skin

    parents = np.concatenate([np.arange(-1, teeth - 1), np.arange(teeth)])
    count = len(parents)
    nodes = Nodes(
        names=[f"n{i}" for i in range(count)],
        parents=parents,
        translation=np.zeros((count, 3)),
        rotation=np.tile([0.0, 0.0, 0.0, 1.0], (count, 1)),
        scale=np.ones((count, 3)),
    )
    return nodes, Skin("teeth", np.arange(teeth, 2 * teeth), np.tile(np.eye(4), (teeth, 1, 1)))


def test_joint_parents_of_a_comb_are_all_roots():
    nodes, skin = comb(60_000)
    assert np.array_equal(skin.joint_parents(nodes), np.full(60_000, -1))


def test_joint_parents_skip_plain_nodes_between_joints():
    from dqtool.model import Nodes, Skin

    # 0 (joint) -> 1 (plain) -> 2 (joint) -> 3 (plain) -> 4 (joint); joints listed out of order
    nodes = Nodes(
        names=list("abcde"),
        parents=np.array([-1, 0, 1, 2, 3]),
        translation=np.zeros((5, 3)),
        rotation=np.tile([0.0, 0.0, 0.0, 1.0], (5, 1)),
        scale=np.ones((5, 3)),
    )
    skin = Skin("", np.array([4, 0, 2]), np.tile(np.eye(4), (3, 1, 1)))
    assert skin.joint_parents(nodes).tolist() == [2, -1, 1]


def test_a_skeleton_root_deep_in_a_long_chain_is_checked_for_every_joint():
    from dqtool.rig.validate import validate

    asset = big.chain_asset(60_000)
    asset.skins[0].skeleton = 5
    findings = validate(asset, select="DQ012").findings
    assert [f.joint for f in findings] == [0, 1, 2, 3, 4]
    assert "is not an ancestor of joint 0 'j0'" in findings[0].message


def test_nearest_bone_rules_refuse_past_their_ceiling_in_one_finding(monkeypatch):
    from dqtool.rig.rules import bones
    from dqtool.rig.validate import validate

    monkeypatch.setattr(bones, "MAX_BONE_PAIRS", 1000)
    findings = validate(big.star_asset(200), select="DQ005,DQ010").findings
    assert [f.code for f in findings] == ["DQ005", "DQ010"]
    for finding in findings:
        assert finding.message.startswith(
            "mesh 0 'strip' primitive 0: not checked: its 512 vertices and 398 bone "
            "segments make 203,776 distances, more than the 1,000"
        )
        assert finding.data["skipped"] is True


def test_nearest_bones_match_the_whole_distance_table():
    from dqtool.rig.rules import ValidationContext
    from dqtool.rig.rules.bones import _top_joints, bone_distances, nearest_bones
    from fixtures.rigs import random_rig

    asset = random_rig()
    context = ValidationContext(asset)
    item = context.skinned_primitives[0]
    table = bone_distances(context, item)
    bones = nearest_bones(context, item)
    np.testing.assert_allclose(bones.distance, table.min(axis=1), rtol=1e-9, atol=1e-12)
    top = _top_joints(item.primitive.joints, item.primitive.weights, table.shape[1])
    has_top = top >= 0
    rows = np.flatnonzero(has_top)
    np.testing.assert_allclose(bones.to_top[rows], table[rows, top[rows]], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(table[np.arange(len(table)), bones.joint], bones.distance, rtol=1e-9, atol=1e-12)


def test_dq011_picks_its_reference_in_linear_time_when_few_joints_are_at_identity():
    """Every joint's rest skin matrix is one common scale: the reference is found among sampled joints (a J x J
    comparison of 60,000 joints would need 230 GB), and no joint is reported."""
    from dqtool.rig.validate import validate

    asset = big.chain_asset(60_000)
    asset.skins[0].inverse_bind = asset.skins[0].inverse_bind @ np.diag([0.5, 0.5, 0.5, 1.0])
    assert validate(asset, select="DQ011").findings == []
