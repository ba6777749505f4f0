"""The individualize library on procedural rigs with known answers: cross-sections, profiles, measuring, fitting."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from test_rest_pose_units import in_centimetres_under_a_scaled_root

from dqtool import animation as anim
from dqtool.errors import InputError, InputErrors
from dqtool.individualize import sections
from dqtool.individualize.fit import Request, individualize
from dqtool.individualize.measure import measure, rest_geometry
from dqtool.individualize.profiles import builtin_names, detect_profile, load_profile, parse_profile
from dqtool.individualize.report import tolerance_mm
from dqtool.rig.validate import validate
from dqtool.skinning.pipeline import RADIUS_ATTRIBUTE, attach_radii, pose_asset
from fixtures.rigs import axis_angle, cylinder_mesh, simple_arm

BOX_ARM_PROFILE = """\
schema: dqtool-profile/1
name: boxarm
measurements:
  upper_arm_length: {kind: length, from: shoulder, to: elbow}
  forearm_length: {kind: length, from: elbow, to: wrist}
  hand_length: {kind: length, from: wrist, to: hand_end}
  upper_arm_girth: {kind: girth, from: shoulder, to: elbow, at: 0.5}
  forearm_girth: {kind: girth, from: elbow, to: wrist, at: 0.3}
  wrist_girth: {kind: girth, from: elbow, to: wrist, at: 0.9}
"""


@pytest.fixture
def box_profile():
    return parse_profile(BOX_ARM_PROFILE, "boxarm.yaml")


def by_name(measured):
    return {(m.name, m.side): m.value_mm for m in measured}


# --- cross-sections ---------------------------------------------------------------------------------------------------


def test_girth_of_a_cylinder_is_its_polygon_perimeter():
    points, _, triangles = cylinder_mesh(1.0, 8.0, 16, 48)
    perimeter, note = sections.girth(points, triangles, np.array([0.0, 3.1, 0.0]), np.array([0.0, 1.0, 0.0]))
    assert perimeter == pytest.approx(2 * 48 * np.sin(np.pi / 48), rel=1e-9) and note == ""


def test_a_tilted_plane_measures_the_ellipse_round_the_limb():
    points, _, triangles = cylinder_mesh(1.0, 8.0, 64, 256)
    tilt = np.radians(30.0)
    perimeter, _ = sections.girth(
        points, triangles, np.array([0.0, 4.0, 0.0]), np.array([np.sin(tilt), np.cos(tilt), 0.0])
    )
    a, b = 1.0 / np.cos(tilt), 1.0  # the ellipse's semi-axes; Ramanujan's perimeter
    h = ((a - b) / (a + b)) ** 2
    assert perimeter == pytest.approx(np.pi * (a + b) * (1 + 3 * h / (10 + np.sqrt(4 - 3 * h))), rel=2e-3)


def test_the_tape_goes_round_the_limb_not_round_the_other_leg():
    points, _, triangles = cylinder_mesh(1.0, 8.0, 8, 32)
    thin = points * [0.5, 1.0, 0.5] + [3.0, 0.0, 0.0]
    both = np.concatenate([points, thin])
    faces = np.concatenate([triangles, triangles + len(points)])
    wide, _ = sections.girth(both, faces, np.array([0.0, 2.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    narrow, _ = sections.girth(both, faces, np.array([3.0, 2.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    assert wide == pytest.approx(2 * 32 * np.sin(np.pi / 32)) and narrow == pytest.approx(wide / 2)


def test_nested_loops_measure_the_outer_one_and_a_miss_says_so():
    points, _, triangles = cylinder_mesh(1.0, 8.0, 8, 32)
    shirt = points * [1.2, 1.0, 1.2]
    both, faces = np.concatenate([points, shirt]), np.concatenate([triangles, triangles + len(points)])
    perimeter, _ = sections.girth(both, faces, np.array([0.0, 2.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    assert perimeter == pytest.approx(1.2 * 2 * 32 * np.sin(np.pi / 32))
    outside, note = sections.girth(points, triangles, np.array([5.0, 2.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    assert outside == pytest.approx(2 * 32 * np.sin(np.pi / 32)) and "nearest loop" in note


def test_hull_perimeter_of_a_square_with_inner_points():
    rng = np.random.default_rng(1)
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    assert sections.hull_perimeter(np.concatenate([square, rng.uniform(0.1, 1.9, (200, 2))])) == pytest.approx(8.0)


# --- profiles ---------------------------------------------------------------------------------------------------------


def test_builtin_profiles_load_and_define_the_standard_names():
    from dqtool.individualize.measurements import STANDARD_NAMES

    assert {"human", "arm", "leg", "mixamo"} <= set(builtin_names())
    for name in ("human", "mixamo"):
        assert set(STANDARD_NAMES) <= set(load_profile(name).definitions), name
    assert load_profile("arm").definitions["upper_arm_length"].sides == {"left"}


def test_a_broken_profile_names_every_problem():
    text = "schema: dqtool-profile/1\nmeasurements:\n  a: {kind: lenght}\n  b: {kind: girth, from: x, to: y}\n"
    with pytest.raises(InputError) as caught:
        parse_profile(text, "p.yaml")
    lines = caught.value.lines()
    assert len(lines) == 2 and "'a'" in lines[0] and "'at'" in lines[1]


def test_detection_picks_the_profile_whose_joints_the_rig_has(box_profile):
    arm = simple_arm()
    with pytest.raises(InputError, match="no built-in profile fits"):
        detect_profile(arm)
    for node, name in enumerate(["shoulder_l", "elbow_l", "wrist_l", "hand_end_l"]):
        arm.nodes.names[node] = name
    assert detect_profile(arm)[0].name == "arm"


# --- measuring --------------------------------------------------------------------------------------------------------


def test_measure_the_box_arm(box_profile):
    values = by_name(measure(simple_arm(), box_profile))
    assert values[("upper_arm_length", "both")] == pytest.approx(2000.0)
    assert values[("hand_length", "both")] == pytest.approx(2000.0)
    assert values[("forearm_girth", "both")] == pytest.approx(2000.0)  # a square tube of side 0.5 m


def test_measure_reads_the_rest_pose_not_the_bind_pose(box_profile):
    bent = bent_at_the_elbow(simple_arm(), 90.0)
    values = by_name(measure(bent, box_profile))
    assert values[("forearm_length", "both")] == pytest.approx(2000.0)
    geometry = rest_geometry(bent)
    wrist = geometry.node_positions[2]
    np.testing.assert_allclose(wrist, [2.0, 2.0, 0.0], atol=1e-9)
    assert values[("forearm_girth", "both")] == pytest.approx(2000.0, rel=1e-6)


def bent_at_the_elbow(asset, degrees):
    """The rig with its elbow's rest rotation bent (the inverse binds keep the straight bind pose)."""
    out = copy.deepcopy(asset)
    out.nodes.rotation[1] = axis_angle([0.0, 0.0, 1.0], degrees)
    return out


# --- fitting ----------------------------------------------------------------------------------------------------------


ARM_REQUESTS = [
    Request("upper_arm_length", "both", 1500.0),
    Request("forearm_length", "both", 1800.0),
    Request("upper_arm_girth", "both", 1300.0),
    Request("forearm_girth", "both", 2300.0),
    Request("wrist_girth", "both", 1600.0),
]


def check_met(result):
    for goal, achieved in zip(result.goals, result.achieved_mm):
        assert abs(achieved - goal.target_mm) <= tolerance_mm(goal.kind, goal.target_mm) / 10, goal.label


def test_fit_meets_every_measurement_and_remeasures_the_same(box_profile):
    arm = simple_arm()
    twin, result = individualize(arm, box_profile, ARM_REQUESTS)
    check_met(result)
    values = by_name(measure(twin, box_profile))
    for goal, achieved in zip(result.goals, result.achieved_mm):
        assert values[(goal.name, goal.side)] == pytest.approx(achieved)
    assert values[("upper_arm_length", "both")] == pytest.approx(1500.0, abs=1e-6)
    assert arm.meshes[0].primitives[0].positions.max() == pytest.approx(6.0)  # the input is left alone


def test_fit_keeps_joints_connected_and_bone_directions(box_profile):
    arm = simple_arm()
    twin, result = individualize(arm, box_profile, ARM_REQUESTS)
    before = anim.global_matrices(arm, None, np.zeros(1))[0][:4, :3, 3]
    after = anim.global_matrices(twin, None, np.zeros(1))[0][:4, :3, 3]
    np.testing.assert_allclose(after[0], before[0])
    bones_before, bones_after = np.diff(before, axis=0), np.diff(after, axis=0)
    ratios = np.linalg.norm(bones_after, axis=1) / np.linalg.norm(bones_before, axis=1)
    np.testing.assert_allclose(ratios[:2], [0.75, 0.9])
    assert ratios[2] == pytest.approx(result.k)  # the unmeasured hand takes the global factor
    np.testing.assert_allclose(
        bones_after / np.linalg.norm(bones_after, axis=1, keepdims=True),
        bones_before / np.linalg.norm(bones_before, axis=1, keepdims=True),
        atol=1e-12,
    )


def test_the_twin_binds_at_its_rest_pose_and_validates_clean(box_profile):
    twin, _ = individualize(simple_arm(), box_profile, ARM_REQUESTS)
    rest = anim.skin_matrices(twin, 0, None, np.zeros(1))[0][0]
    np.testing.assert_allclose(rest, np.broadcast_to(np.eye(4), rest.shape), atol=1e-9)
    assert not validate(twin).findings


def test_stature_sets_the_unmeasured_segments_and_lengths_set_it_otherwise(box_profile):
    _, result = individualize(simple_arm(), box_profile, ARM_REQUESTS[:2])
    assert result.k == pytest.approx(np.sqrt(0.75 * 0.9))
    height_profile = parse_profile(BOX_ARM_PROFILE + "  span: {kind: height}\n", "p.yaml")
    twin, result = individualize(simple_arm(), height_profile, ARM_REQUESTS[:2] + [Request("span", "both", 450.0)])
    check_met(result)  # the arm lies along x: its "height" is its thickness, set by k alone
    assert result.k == pytest.approx(0.9, rel=1e-3)


def test_translation_keys_scale_with_their_parents_bone(box_profile):
    arm = simple_arm()
    arm.animations[0].channels.append(copy.deepcopy(arm.animations[0].channels[0]))
    arm.animations[0].channels[-1].node = 2  # the wrist slides along the forearm
    twin, result = individualize(arm, box_profile, ARM_REQUESTS)
    wrist = twin.animations[0].channels[-1]
    np.testing.assert_allclose(wrist.values, arm.animations[0].channels[0].values * 0.9)


def test_a_centimetre_rig_with_its_bind_pose_off_the_rest_pose_fits(box_profile):
    rig = in_centimetres_under_a_scaled_root(bent_at_the_elbow(simple_arm(), 40.0))
    rig.scene_roots = [5, 4]
    twin, result = individualize(rig, box_profile, ARM_REQUESTS)
    check_met(result)
    posed = pose_asset(twin, "dqs-bc", 0, [0.0, 1.0, 2.0])[0].deformed.positions
    assert np.isfinite(posed).all()


def test_fit_recomputes_stored_joint_radii_and_scales_morph_targets(box_profile):
    arm = attach_radii(simple_arm())
    primitive = arm.meshes[0].primitives[0]
    primitive.targets = [{"POSITION": np.tile(np.array([[0.0, 0.0, 0.1]], np.float32), (primitive.vertex_count, 1))}]
    twin, result = individualize(arm, box_profile, ARM_REQUESTS)
    fitted = twin.meshes[0].primitives[0]
    expected = attach_radii(copy.deepcopy(twin)).meshes[0].primitives[0].attributes[RADIUS_ATTRIBUTE]
    np.testing.assert_allclose(fitted.attributes[RADIUS_ATTRIBUTE], expected)
    mid_upper_arm = np.flatnonzero(np.isclose(primitive.positions[:, 0], 1.0))
    radial = 1300.0 / 2000.0  # the delta points across the bone there, weight all on the shoulder
    np.testing.assert_allclose(fitted.targets[0]["POSITION"][mid_upper_arm, 2], 0.1 * radial, rtol=2e-3)


def test_problems_before_a_fit_are_reported_together(box_profile):
    with pytest.raises(InputErrors) as caught:
        individualize(
            simple_arm(), box_profile, [Request("stature", "both", 1700.0), Request("upper_arm_length", "left", 300.0)]
        )
    assert len(caught.value.lines()) == 2


def test_two_measurements_of_one_bone_are_refused(box_profile):
    profile = parse_profile(BOX_ARM_PROFILE + "  arm_length: {kind: length, from: shoulder, to: wrist}\n", "p")
    with pytest.raises(InputError, match="both set the length"):
        individualize(simple_arm(), profile, [Request("arm_length", "both", 3000.0), ARM_REQUESTS[0]])


# --- a rig nobody here wrote ------------------------------------------------------------------------------------------

FIGURE_PROFILE = """\
schema: dqtool-profile/1
name: figure
measurements:
  stature: {kind: height}
  upper_arm_length:
    kind: length
    left: {from: arm_joint_L_1, to: arm_joint_L_2}
    right: {from: arm_joint_R_1, to: arm_joint_R_2}
  thigh_length:
    kind: length
    left: {from: leg_joint_L_1, to: leg_joint_L_2}
    right: {from: leg_joint_R_1, to: leg_joint_R_2}
  thigh_girth:
    kind: girth
    at: 0.3
    left: {from: leg_joint_L_1, to: leg_joint_L_2}
    right: {from: leg_joint_R_1, to: leg_joint_R_2}
"""


def test_a_shared_rig_with_a_users_profile_fits_within_tolerance():
    from conftest import SHARED_ASSETS

    from dqtool.io.files import load

    figure = load(SHARED_ASSETS / "gltf" / "RiggedFigure" / "RiggedFigure.glb")  # flat-shaded: split vertices
    profile = parse_profile(FIGURE_PROFILE, "figure.yaml")
    template = by_name(measure(figure, profile))
    assert template[("thigh_girth", "left")] > 0
    requests = [
        Request("stature", "both", 1700.0),
        Request("upper_arm_length", "left", 300.0),
        Request("upper_arm_length", "right", 310.0),
        Request("thigh_length", "both", 420.0),
        Request("thigh_girth", "both", 1.1 * template[("thigh_girth", "left")]),
    ]
    twin, result = individualize(figure, profile, requests)
    check_met(result)
    before = {(f.code, f.severity) for f in validate(figure).findings}
    assert {(f.code, f.severity) for f in validate(twin).findings} <= before
