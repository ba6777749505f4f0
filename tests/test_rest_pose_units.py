"""dqs-bc measures radii in rest-pose world space: a centimetre rig under a 0.01-scaled root deforms like the
same rig in metres (method.md section 3), whether the radii are computed while posing or stored by ``radii``."""

from __future__ import annotations

import copy

import numpy as np

from dqtool.model import Nodes
from dqtool.skinning.pipeline import RADIUS_ATTRIBUTE, attach_radii, pose_asset
from fixtures.rigs import bent_cylinder

CM = np.diag([100.0, 100.0, 100.0, 1.0])
M = np.diag([0.01, 0.01, 0.01, 1.0])


def in_centimetres_under_a_scaled_root(asset):
    """The same rig authored in centimetres (mesh, joint offsets, inverse binds) below a root scaled by 0.01."""
    out = copy.deepcopy(asset)
    nodes = out.nodes
    root = len(nodes)
    parents = np.append(nodes.parents, -1)
    skin = out.skins[0]
    for joint in skin.joints:
        if parents[joint] < 0:
            parents[joint] = root
    translation = np.vstack([nodes.translation, np.zeros((1, 3))])
    translation[skin.joints] *= 100.0
    out.nodes = Nodes(
        names=nodes.names + ["centimetres"],
        parents=parents,
        translation=translation,
        rotation=np.vstack([nodes.rotation, [[0.0, 0.0, 0.0, 1.0]]]),
        scale=np.vstack([nodes.scale, [[0.01, 0.01, 0.01]]]),
        extras=(nodes.extras or [{} for _ in range(root)]) + [{}],
    )
    skin.inverse_bind = CM @ skin.inverse_bind @ M
    primitive = out.meshes[0].primitives[0]
    primitive.positions = (primitive.positions * 100.0).astype(np.float32)
    out.scene_roots = [root if r in skin.joints else r for r in out.scene_roots]
    return out


def test_a_centimetre_rig_under_a_scaled_root_deforms_like_the_metre_rig():
    metres = bent_cylinder(rings=20, segments=8)
    centimetres = in_centimetres_under_a_scaled_root(metres)
    for method in ("lbs", "dqs", "dqs-bc"):
        a = pose_asset(metres, method, 0, [1.0])[0].deformed.positions
        b = pose_asset(centimetres, method, 0, [1.0])[0].deformed.positions
        np.testing.assert_allclose(b, a, atol=1e-4, err_msg=method)  # float32 mesh rounding in centimetres
    stored_m = attach_radii(copy.deepcopy(metres)).meshes[0].primitives[0].attributes[RADIUS_ATTRIBUTE]
    stored_cm = attach_radii(copy.deepcopy(centimetres)).meshes[0].primitives[0].attributes[RADIUS_ATTRIBUTE]
    np.testing.assert_allclose(stored_cm, stored_m, rtol=1e-5)
