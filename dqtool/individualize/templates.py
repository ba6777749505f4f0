"""The built-in template rigs for patient twins: ``human()``, ``arm()`` and ``leg()`` (``dqtool template``).

Each is built in code, the same on every run: an implicit body (round cones along the bones, an elliptic trunk,
ellipsoids for the head; :mod:`.template_mesh`) polygonised into one closed, outward, skinned triangle mesh with
normals and a front-projected ``TEXCOORD_0``; joints whose local +Y points to their child, listed root first in
depth order, bound in the rest pose; and one LINEAR animation (``walk`` or ``flex``).  Units are metres, +Y up,
facing +Z, the subject's left on +X, soles on y = 0.

Proportions: adult, the mean of the male and female medians of ANSUR II (the 2012 US Army Anthropometric Survey,
public working databases, n = 4,082 men and 1,986 women; Gordon et al., NATICK/TR-15/007), variable names as in
the survey.  The survey measures surface landmarks; how each joint centre is placed from them is said where it is
computed (``skeleton_positions``).  Girths are met at the measurement sites of ``GIRTH_SITES`` (the fractions
along a bone that the ``human`` profile measures); the relaxed mesh comes within a few percent of them.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from ..model import Asset
from .template_mesh import Cone, Ellipsoid, Part, Trunk, cone_chain, front_projection, polygonise
from .template_rig import (
    Skeleton,
    bone_weights,
    flex,
    rest_world,
    rigid_inverse,
    skeleton_nodes,
    skinned_asset,
    skinned_primitive,
    walk,
    world_rotations,
)

# Medians in mm, (male, female), ANSUR II public working databases (unweighted), by the survey's variable names.
ANSUR_II_MEDIANS_MM: dict[str, tuple[float, float]] = {
    "stature": (1755.0, 1626.0),
    "trochanterionheight": (899.0, 844.0),
    "kneeheightmidpatella": (487.0, 448.0),
    "lateralmalleolusheight": (73.0, 63.0),
    "acromialheight": (1439.0, 1332.0),
    "biacromialbreadth": (415.0, 365.0),
    "acromionradialelength": (335.0, 311.0),
    "radialestylionlength": (267.0, 240.5),
    "handlength": (193.0, 180.0),
    "footlength": (271.0, 246.0),
    "hipbreadth": (344.0, 353.0),
    "thighcircumference": (624.0, 613.0),
    "calfcircumference": (392.0, 372.0),
    "anklecircumference": (228.0, 215.0),
    "bicepscircumferenceflexed": (357.0, 304.0),
    "forearmcircumferenceflexed": (310.0, 263.0),
    "wristcircumference": (176.0, 154.0),
    "neckcircumference": (395.0, 328.0),
    "chestcircumference": (1056.0, 940.0),
    "waistcircumference": (937.0, 852.0),
    "buttockcircumference": (1017.0, 1018.5),
    "headcircumference": (574.0, 560.0),
}


@dataclass(frozen=True)
class Proportions:
    """Body measurements in metres, named as the ANSUR II variables they come from."""

    stature: float
    trochanterionheight: float
    kneeheightmidpatella: float
    lateralmalleolusheight: float
    acromialheight: float
    biacromialbreadth: float
    acromionradialelength: float
    radialestylionlength: float
    handlength: float
    footlength: float
    hipbreadth: float
    thighcircumference: float
    calfcircumference: float
    anklecircumference: float
    bicepscircumferenceflexed: float
    forearmcircumferenceflexed: float
    wristcircumference: float
    neckcircumference: float
    chestcircumference: float
    waistcircumference: float
    buttockcircumference: float
    headcircumference: float

    @classmethod
    def from_medians(cls, medians_mm: dict[str, tuple[float, float]]) -> Proportions:
        """The mean of the male and female medians, in metres."""
        return cls(**{f.name: sum(medians_mm[f.name]) / 2000.0 for f in fields(cls)})

    def scaled(self, length: float = 1.0, girth: float = 1.0) -> Proportions:
        """Heights, lengths and breadths times ``length``, circumferences times ``girth``."""
        return replace(
            self,
            **{
                f.name: getattr(self, f.name) * (girth if f.name.endswith("circumference") else length)
                for f in fields(self)
            },
        )


ADULT = Proportions.from_medians(ANSUR_II_MEDIANS_MM)
"""The template's body: stature 1.6905 m."""

# Girth sites (joint, child, fraction along the bone) -> the ANSUR circumference the template has there.  The
# fractions are the ``human`` profile's; chest, waist and buttock are horizontal, at heights of TRUNK_LEVELS.
GIRTH_SITES: dict[str, tuple[str, str, float, str]] = {
    "upper_arm": ("shoulder_l", "elbow_l", 0.5, "bicepscircumferenceflexed"),
    "forearm": ("elbow_l", "wrist_l", 0.25, "forearmcircumferenceflexed"),
    "wrist": ("elbow_l", "wrist_l", 0.95, "wristcircumference"),
    "thigh": ("hip_l", "knee_l", 0.15, "thighcircumference"),
    "calf": ("knee_l", "ankle_l", 0.3, "calfcircumference"),
    "ankle": ("knee_l", "ankle_l", 0.85, "anklecircumference"),
    "neck": ("neck", "head", 0.5, "neckcircumference"),
}

# --- where the joints go (fractions of stature unless said otherwise) -----------------------------------------------

HIP_BELOW_TROCHANTERION = 0.012  # the hip joint centre sits about 2 cm below the top of the greater trochanter
HIP_SPACING = 0.6  # hip joint centres this share of hipbreadth apart: wide enough that the upper thighs part
LEG_SPREAD_DEG = 6.0  # legs abducted so that a tape round one thigh misses the other
ARM_DROP_DEG = 45.0  # A-pose: the arms this far below horizontal, in the frontal plane
SHOULDER_BELOW_ACROMION = 0.027  # the humeral head centre about 4.5 cm below the acromion...
SHOULDER_INSIDE_ACROMION = 0.006  # ... and 1 cm medial to it
SPINE_HEIGHT, CHEST_HEIGHT, NECK_HEIGHT, HEAD_HEIGHT = 0.58, 0.715, 0.83, 0.93  # lumbar, mid-thorax, C7, skull base
CLAVICLE_INSIDE, CLAVICLE_BELOW_ACROMION, CLAVICLE_FORWARD = 0.015, 0.015, 0.015  # the sternoclavicular joint
HEEL_BEHIND_ANKLE = 0.2  # share of footlength behind the ankle centre
BALL_OF_FOOT = 0.72  # share of footlength from the heel to the ball (the foot_l joint)
BALL_HEIGHT, TOE_HEIGHT = 0.085, 0.05  # shares of footlength: the ball joint and the toe tip above the floor

# --- the trunk: level -> (height as a share of stature, or None at hip-joint height; the ellipse's share of the
# ANSUR circumference named; its width/depth ratio) ------------------------------------------------------------------
TRUNK_LEVELS: dict[str, tuple[float | None, float, str, float]] = {
    "crotch": (None, 0.74, "buttockcircumference", 1.15),
    "buttock": (0.527, 0.97, "buttockcircumference", 1.2),
    "waist": (0.60, 1.0, "waistcircumference", 1.2),
    "chest": (0.72, 1.0, "chestcircumference", 1.22),
    "axilla": (0.775, 0.92, "chestcircumference", 1.35),
    "shoulders": (0.815, 0.56, "chestcircumference", 1.33),
}
TRUNK_BOTTOM_DOME, TRUNK_TOP_DOME = 0.018, 0.03  # shares of stature
TRUNK_GIRTHS = {"buttock": "buttockcircumference", "waist": "waistcircumference", "chest": "chestcircumference"}
"""Levels whose horizontal girth is the ANSUR circumference (the buttock ellipse is a little smaller: the blend
with the thighs' tops makes up the rest)."""
TRUNK_FORWARD = {"crotch": -0.005, "buttock": -0.008, "waist": 0.0, "chest": 0.006, "axilla": 0.0, "shoulders": -0.006}

# --- blends (metres) and mesh resolution ----------------------------------------------------------------------------
LIMB_BLEND = 0.003  # within a limb's chain of cones: rounds the creases, inflates a girth by at most 0.75 mm
JOIN_BLEND = 0.03  # limbs, neck and head onto the trunk
WRIST_BLEND = 0.012  # the flat mitten onto the round wrist: a smaller blend leaves a crease the mesh folds in
HUMAN_SPACING, LIMB_SPACING = 0.013, 0.01


def skeleton_positions(p: Proportions, arm_drop_deg: float = ARM_DROP_DEG) -> dict[str, np.ndarray]:
    """World rest positions ``(3,)`` of the human template's joints, by name.

    Landmark to joint centre: hip = trochanterionheight - HIP_BELOW_TROCHANTERION·stature; knee =
    kneeheightmidpatella; ankle = lateralmalleolusheight; shoulder below and inside the acromion
    (acromialheight, biacromialbreadth / 2); upper arm, forearm and hand lengths = acromionradialelength,
    radialestylionlength, handlength along the arm; the foot spans footlength from heel to toe tip; head_end at
    stature.  The right side mirrors the left in x.
    """
    s = p.stature
    hip_y = p.trochanterionheight - HIP_BELOW_TROCHANTERION * s
    at = {
        "pelvis": [0.0, hip_y, 0.0],
        "spine": [0.0, SPINE_HEIGHT * s, -0.005 * s],
        "chest": [0.0, CHEST_HEIGHT * s, 0.0],
        "neck": [0.0, NECK_HEIGHT * s, -0.01 * s],
        "head": [0.0, HEAD_HEIGHT * s, 0.0],
        "head_end": [0.0, s, 0.0],
    }
    left = left_arm_positions(p, arm_drop_deg) | left_leg_positions(p, hip_y)
    for name, position in left.items():
        at[f"{name}_l"] = position
        at[f"{name}_r"] = np.asarray(position) * [-1.0, 1.0, 1.0]
    return {name: np.asarray(value, dtype=np.float64) for name, value in at.items()}


def left_arm_positions(p: Proportions, arm_drop_deg: float) -> dict[str, np.ndarray]:
    s = p.stature
    shoulder = np.array(
        [p.biacromialbreadth / 2 - SHOULDER_INSIDE_ACROMION * s, p.acromialheight - SHOULDER_BELOW_ACROMION * s, 0.0]
    )
    drop = np.radians(arm_drop_deg)
    arm = np.array([np.cos(drop), -np.sin(drop), 0.0])
    upper, forearm, hand = np.cumsum([p.acromionradialelength, p.radialestylionlength, p.handlength])
    return {
        "clavicle": np.array(
            [CLAVICLE_INSIDE * s, p.acromialheight - CLAVICLE_BELOW_ACROMION * s, CLAVICLE_FORWARD * s]
        ),
        "shoulder": shoulder,
        "elbow": shoulder + upper * arm,
        "wrist": shoulder + forearm * arm,
        "hand_end": shoulder + hand * arm,
    }


def left_leg_positions(p: Proportions, hip_y: float) -> dict[str, np.ndarray]:
    hip_x = HIP_SPACING * p.hipbreadth / 2
    spread = np.tan(np.radians(LEG_SPREAD_DEG))
    ankle_x = hip_x + (hip_y - p.lateralmalleolusheight) * spread
    heel_z = -HEEL_BEHIND_ANKLE * p.footlength
    return {
        "hip": np.array([hip_x, hip_y, 0.0]),
        "knee": np.array([hip_x + (hip_y - p.kneeheightmidpatella) * spread, p.kneeheightmidpatella, 0.0]),
        "ankle": np.array([ankle_x, p.lateralmalleolusheight, 0.0]),
        "foot": np.array([ankle_x, BALL_HEIGHT * p.footlength, heel_z + BALL_OF_FOOT * p.footlength]),
        "toe_end": np.array([ankle_x, TOE_HEIGHT * p.footlength, heel_z + p.footlength]),
    }


HUMAN_PARENTS: dict[str, str | None] = {
    "pelvis": None,
    "spine": "pelvis",
    "chest": "spine",
    "neck": "chest",
    "head": "neck",
    "head_end": "head",
    **{
        name: parent
        for side in "lr"
        for name, parent in (
            (f"clavicle_{side}", "chest"),
            (f"shoulder_{side}", f"clavicle_{side}"),
            (f"elbow_{side}", f"shoulder_{side}"),
            (f"wrist_{side}", f"elbow_{side}"),
            (f"hand_end_{side}", f"wrist_{side}"),
            (f"hip_{side}", "pelvis"),
            (f"knee_{side}", f"hip_{side}"),
            (f"ankle_{side}", f"knee_{side}"),
            (f"foot_{side}", f"ankle_{side}"),
            (f"toe_end_{side}", f"foot_{side}"),
        )
    },
}
"""The human template's hierarchy: joint -> parent (None at the root)."""


# --- the body shape ------------------------------------------------------------------------------------------------


def radius(circumference: float) -> float:
    return circumference / (2.0 * np.pi)


def ellipse_half_axes(perimeter: float, aspect: float) -> tuple[float, float]:
    """Half width and half depth of the ellipse with this perimeter and width/depth ``aspect`` (Ramanujan)."""
    depth = perimeter / (np.pi * (3 * (aspect + 1) - np.sqrt((3 * aspect + 1) * (aspect + 3))))
    return aspect * depth, depth


def along(start: np.ndarray, end: np.ndarray, fractions) -> np.ndarray:
    """``(F, 3)`` points at ``fractions`` of the way from ``start`` to ``end``."""
    return start + np.asarray(fractions, dtype=np.float64)[:, None] * (end - start)


def trunk(p: Proportions, at: dict[str, np.ndarray]) -> Trunk:
    rows = []
    for level, (height, share, girth, aspect) in TRUNK_LEVELS.items():
        y = at["pelvis"][1] if height is None else height * p.stature
        rows.append((y, *ellipse_half_axes(share * getattr(p, girth), aspect), TRUNK_FORWARD[level] * p.stature))
    levels, widths, depths, centres = (np.array(column) for column in zip(*rows))
    return Trunk(levels, widths, depths, centres, TRUNK_BOTTOM_DOME * p.stature, TRUNK_TOP_DOME * p.stature)


def leg_shapes(p: Proportions, at: dict[str, np.ndarray], side: str) -> tuple:
    """Thigh and shank as one chain of round cones (girths at the GIRTH_SITES fractions), and the foot."""
    hip, knee, ankle = at[f"hip_{side}"], at[f"knee_{side}"], at[f"ankle_{side}"]
    thigh, calf, ankle_r = radius(p.thighcircumference), radius(p.calfcircumference), radius(p.anklecircumference)
    knee_r = 0.96 * calf
    points = np.concatenate([along(hip, knee, [0.0, 0.15, 0.55, 0.9]), along(knee, ankle, [0.0, 0.3, 0.7, 0.85, 1.0])])
    radii = [0.88 * thigh, thigh, 0.8 * thigh, 1.02 * knee_r, knee_r, calf, 0.75 * calf, ankle_r, 0.98 * ankle_r]
    return tuple(cone_chain(points, radii)) + foot_shapes(p, at, side)


def foot_shapes(p: Proportions, at: dict[str, np.ndarray], side: str) -> tuple:
    """Heel, sole, instep and toes; every sole cone is flattened onto y = 0."""
    foot = p.footlength
    ankle, ball, toe = at[f"ankle_{side}"], at[f"foot_{side}"], at[f"toe_end_{side}"]
    heel_r, ball_r, toe_r = 0.13 * foot, 0.19 * foot, 0.1 * foot
    flat = 0.5
    heel_centre = np.array([ankle[0], heel_r, ankle[2] - HEEL_BEHIND_ANKLE * foot + heel_r])
    sole_heel = np.array([ankle[0], heel_r * flat, heel_centre[2]])
    sole_ball = np.array([ball[0], ball_r * flat, ball[2]])
    toe_tip = np.array([toe[0], toe_r * flat, toe[2] - toe_r])
    up = np.array([0.0, 1.0, 0.0])
    return (
        Ellipsoid(heel_centre, np.full(3, heel_r)),
        Cone(sole_heel, sole_ball, heel_r, ball_r, thin_axis=up, flatness=flat),
        Cone(ankle, sole_ball + [0.0, 0.4 * ball_r, -0.1 * foot], radius(p.anklecircumference), 0.5 * ball_r),
        Cone(sole_ball, toe_tip, ball_r, toe_r, thin_axis=up, flatness=flat),
    )


def arm_shapes(p: Proportions, at: dict[str, np.ndarray], side: str, with_clavicle: bool) -> tuple[tuple, tuple]:
    """Shoulder cap, upper arm and forearm (girths at the GIRTH_SITES fractions); a mitten hand whose palm faces the
    body in the A-pose (down in a T-pose)."""
    shoulder, elbow, wrist, tip = (at[f"{j}_{side}"] for j in ("shoulder", "elbow", "wrist", "hand_end"))
    biceps, forearm, wrist_r = (
        radius(p.bicepscircumferenceflexed),
        radius(p.forearmcircumferenceflexed),
        radius(p.wristcircumference),
    )
    elbow_r = 0.8 * biceps
    points = np.concatenate([along(shoulder, elbow, [0.0, 0.5, 0.88]), along(elbow, wrist, [0.0, 0.25, 0.95, 1.0])])
    radii = [0.92 * biceps, biceps, 1.02 * elbow_r, elbow_r, forearm, wrist_r, 0.98 * wrist_r]
    shapes = (Ellipsoid(shoulder, np.full(3, 1.05 * biceps)),) + tuple(cone_chain(points, radii))
    if with_clavicle:
        shapes += (Cone(at[f"clavicle_{side}"], shoulder, 0.75 * biceps, 0.95 * biceps),)
    return shapes, hand_shapes(p, wrist, tip)


def hand_shapes(p: Proportions, wrist: np.ndarray, tip: np.ndarray) -> tuple:
    direction = (tip - wrist) / np.linalg.norm(tip - wrist)
    thin = np.cross([0.0, 0.0, 1.0], direction)
    thin /= np.linalg.norm(thin)
    palm_r, finger_r = 0.23 * p.handlength, 0.17 * p.handlength
    knuckles = along(wrist, tip, [0.5])[0]
    return (
        Cone(along(wrist, tip, [0.22])[0], knuckles, 0.8 * palm_r, palm_r, thin_axis=thin, flatness=0.34),
        Cone(knuckles, tip - finger_r * direction, palm_r, finger_r, thin_axis=thin, flatness=0.45),
    )


def head_shapes(p: Proportions, at: dict[str, np.ndarray]) -> tuple:
    """Neck cone (neckcircumference at mid-neck), cranium (headcircumference round its equator) and jaw."""
    s = p.stature
    neck_r = radius(p.neckcircumference)
    half_width, half_depth = ellipse_half_axes(p.headcircumference, 0.8)
    cranium_height = 0.059 * s
    top = at["head_end"]
    return (
        Cone(at["neck"], at["head"], 1.025 * neck_r, 0.975 * neck_r),
        Ellipsoid(top - [0.0, cranium_height, -0.006 * s], np.array([half_width, cranium_height, half_depth])),
        Ellipsoid(top - [0.0, 0.08 * s, -0.021 * s], np.array([0.7, 0.45, 0.6]) * half_width),
    )


def human_parts(p: Proportions, at: dict[str, np.ndarray]) -> list[Part]:
    """Trunk; head and neck; the legs (a hard union of the two: they must not merge); the arms."""
    return [
        Part(((trunk(p, at),),)),
        Part((head_shapes(p, at),), LIMB_BLEND, join=JOIN_BLEND),
        Part(tuple(leg_shapes(p, at, side) for side in "lr"), LIMB_BLEND, join=JOIN_BLEND),
        *(Part(arm_shapes(p, at, side, with_clavicle=True), LIMB_BLEND, WRIST_BLEND, JOIN_BLEND) for side in "lr"),
    ]


def arm_parts(p: Proportions, at: dict[str, np.ndarray]) -> list[Part]:
    return [Part(arm_shapes(p, at, "l", with_clavicle=False), LIMB_BLEND, WRIST_BLEND)]


def leg_parts(p: Proportions, at: dict[str, np.ndarray]) -> list[Part]:
    return [Part((leg_shapes(p, at, "l"),), LIMB_BLEND)]


# --- the templates -------------------------------------------------------------------------------------------------


def build(
    name: str, parent_of: dict[str, str | None], at: dict[str, np.ndarray], parts: list[Part], spacing: float
) -> tuple[Asset, Skeleton]:
    """A skinned asset bound in its rest pose: joint nodes 0..J-1 (depth order), then the mesh node ``name``."""
    skeleton = Skeleton.from_tree(parent_of, {joint: at[joint] for joint in parent_of})
    positions, normals, triangles = polygonise(parts, spacing)
    joints, weights = bone_weights(positions, skeleton.heads, skeleton.parents)
    primitive = skinned_primitive(positions, normals, triangles, joints, weights, front_projection(positions))
    nodes = skeleton_nodes(skeleton, world_rotations(skeleton), extra=[name])
    count = len(skeleton.names)
    inverse_bind = rigid_inverse(rest_world(nodes)[:count])
    asset = skinned_asset(name, nodes, np.arange(count), inverse_bind, primitive, count, [0, count], [])
    return asset, skeleton


def human() -> Asset:
    """The adult human template (ADULT proportions, A-pose) with the ``walk`` animation."""
    at = skeleton_positions(ADULT)
    asset, _ = build("human", HUMAN_PARENTS, at, human_parts(ADULT, at), HUMAN_SPACING)
    asset.animations = [walk(asset.nodes, {name: name for name in HUMAN_PARENTS})]
    return asset


ARM_CHAIN = ("shoulder_l", "elbow_l", "wrist_l", "hand_end_l")
LEG_CHAIN = ("hip_l", "knee_l", "ankle_l", "foot_l", "toe_end_l")


def arm() -> Asset:
    """The human template's left arm alone (shoulder cap to mitten hand, where it is on the human), ``flex``:
    shoulder 30 degrees forward, elbow 120 degrees."""
    at = skeleton_positions(ADULT)
    parents = {joint: (ARM_CHAIN[i - 1] if i else None) for i, joint in enumerate(ARM_CHAIN)}
    asset, _ = build("arm", parents, at, arm_parts(ADULT, at), LIMB_SPACING)
    asset.animations = [flex(asset.nodes, ARM_CHAIN, (30.0, 120.0))]
    return asset


def leg() -> Asset:
    """The human template's left leg alone (upper thigh to foot, where it is on the human), ``flex``: hip 45
    degrees forward, knee 90 degrees back, ankle 10 degrees."""
    at = skeleton_positions(ADULT)
    parents = {joint: (LEG_CHAIN[i - 1] if i else None) for i, joint in enumerate(LEG_CHAIN)}
    asset, _ = build("leg", parents, at, leg_parts(ADULT, at), LIMB_SPACING)
    asset.animations = [flex(asset.nodes, LEG_CHAIN, (45.0, -90.0, 10.0))]
    return asset


TEMPLATES = {"human": human, "arm": arm, "leg": leg}
"""The built-in templates by name: each a function returning a new Asset."""
