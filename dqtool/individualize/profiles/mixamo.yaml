schema: dqtool-profile/1
name: mixamo
joint_prefixes: [mixamorig_, mixamorig1_, mixamorig2_]
description: "Mixamo skeletons (also Ready Player Me and many glTF characters): Hips, Spine, LeftArm, LeftForeArm, LeftUpLeg...; the mixamorig: prefix optional"
measurements:
  stature: {kind: height}
  upper_arm_length:
    kind: length
    left: {from: LeftArm, to: LeftForeArm}
    right: {from: RightArm, to: RightForeArm}
  forearm_length:
    kind: length
    left: {from: LeftForeArm, to: LeftHand}
    right: {from: RightForeArm, to: RightHand}
  hand_length:
    kind: length
    left: {from: LeftHand, to: LeftHandMiddle4}
    right: {from: RightHand, to: RightHandMiddle4}
  thigh_length:
    kind: length
    left: {from: LeftUpLeg, to: LeftLeg}
    right: {from: RightUpLeg, to: RightLeg}
  shank_length:
    kind: length
    left: {from: LeftLeg, to: LeftFoot}
    right: {from: RightLeg, to: RightFoot}
  foot_length:
    kind: extent
    horizontal: true
    left: {from: LeftFoot, to: LeftToe_End}
    right: {from: RightFoot, to: RightToe_End}
  upper_arm_girth:
    kind: girth
    at: 0.5
    left: {from: LeftArm, to: LeftForeArm}
    right: {from: RightArm, to: RightForeArm}
  forearm_girth:
    kind: girth
    at: 0.25
    left: {from: LeftForeArm, to: LeftHand}
    right: {from: RightForeArm, to: RightHand}
  wrist_girth:
    kind: girth
    at: 0.95
    left: {from: LeftForeArm, to: LeftHand}
    right: {from: RightForeArm, to: RightHand}
  thigh_girth:
    kind: girth
    at: 0.15
    left: {from: LeftUpLeg, to: LeftLeg}
    right: {from: RightUpLeg, to: RightLeg}
  knee_girth:
    kind: girth
    at: 0.0
    left: {from: LeftLeg, to: LeftFoot}
    right: {from: RightLeg, to: RightFoot}
  calf_girth:
    kind: girth
    at: 0.3
    left: {from: LeftLeg, to: LeftFoot}
    right: {from: RightLeg, to: RightFoot}
  ankle_girth:
    kind: girth
    at: 0.85
    left: {from: LeftLeg, to: LeftFoot}
    right: {from: RightLeg, to: RightFoot}
  neck_girth: {kind: girth, from: Neck, to: Head, at: 0.5}
