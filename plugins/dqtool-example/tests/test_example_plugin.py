"""The example plugin works through dqtool's hooks: its method poses, its rule fires, its command runs."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner

from dqtool import plugins
from dqtool.cli.main import cli
from dqtool.skinning.base import SkinningJob


def rigid_job(frames: int = 2) -> SkinningJob:
    turn = np.eye(4)[None, None].repeat(frames, 0).repeat(2, 1)
    turn[:, 1, :3, 3] = [0.0, 0.0, 5.0]  # joint 1 moves by +5 z
    return SkinningJob(
        positions=np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
        normals=None,
        tangents=None,
        joints=np.array([[0, 1], [1, 0]]),
        weights=np.array([[0.7, 0.3], [0.6, 0.4]]),
        skin_matrices=turn,
        joint_globals=turn,
        joint_parents=np.array([-1, 0]),
        rest_globals=np.eye(4)[None].repeat(2, 0),
    )


def test_rigid_method_follows_the_top_joint_only():
    method = plugins.skinning_methods()["rigid"]
    result = method.deform(rigid_job())
    np.testing.assert_allclose(result.positions[1], [[1.0, 0.0, 0.0], [0.0, 1.0, 5.0]])


def test_joints_command_and_rule(tmp_path):
    from dqtool.io.gltf import write_gltf
    from fixtures.rigs import bent_cylinder

    asset = bent_cylinder()
    asset.nodes.names[1] = asset.nodes.names[0]  # two joints named alike
    path = tmp_path / "dup.glb"
    write_gltf(asset, path)
    runner = CliRunner()
    result = runner.invoke(cli, ["joints", str(path)])
    assert result.exit_code == 0
    assert result.stdout.splitlines()[0].startswith("0:0 0 ")
    result = runner.invoke(cli, ["validate", str(path), "--format", "json", "--select", "EX001"])
    findings = json.loads(result.stdout)["findings"]
    assert [f["code"] for f in findings] == ["EX001"]
