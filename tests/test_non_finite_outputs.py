"""Nothing non-finite is ever written: a value the input leads to that overflows stops the command, naming it."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from dqtool.errors import InputError
from dqtool.io.files import save
from fixtures.rigs import simple_arm


def overflowing_arm():
    """A valid file whose nested joint scales overflow float64 when composed (1e200 * 1e200)."""
    arm = simple_arm()
    arm.nodes.scale[0] = arm.nodes.scale[1] = [1e200, 1e200, 1e200]
    return arm


def test_save_refuses_nan_and_names_the_object(tmp_path):
    arm = copy.deepcopy(simple_arm())
    arm.source_path = "arm.glb"
    arm.meshes[0].primitives[0].positions[5, 1] = np.nan
    with pytest.raises(InputError, match=r"arm.glb: mesh 0 'arm' primitive 0 POSITION holds NaN or infinity"):
        save(arm, tmp_path / "out.glb")
    assert not list(tmp_path.iterdir())


def test_pose_refuses_overflowing_points_in_every_format(run_cli, tmp_path):
    save(overflowing_arm(), tmp_path / "huge.glb")
    for suffix in (".npy", ".obj", ".glb"):
        code, _, err = run_cli("pose", tmp_path / "huge.glb", "--time", "1", "-o", tmp_path / f"out{suffix}")
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and "huge.glb" in lines[0], err
        assert "NaN or infinity" in lines[0] or "beyond the 1e+15 dqtool computes with" in lines[0], err
        assert not (tmp_path / f"out{suffix}").exists()
