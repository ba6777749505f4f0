schema: dqtool-profile/1
name: arm
description: "dqtool's built-in arm template (dqtool template arm): a left arm from the shoulder to the hand"
measurements:
  upper_arm_length:
    kind: length
    left: {from: shoulder_l, to: elbow_l}
  forearm_length:
    kind: length
    left: {from: elbow_l, to: wrist_l}
  hand_length:
    kind: length
    left: {from: wrist_l, to: hand_end_l}
  upper_arm_girth:
    kind: girth
    at: 0.5
    left: {from: shoulder_l, to: elbow_l}
  forearm_girth:
    kind: girth
    at: 0.25
    left: {from: elbow_l, to: wrist_l}
  wrist_girth:
    kind: girth
    at: 0.95
    left: {from: elbow_l, to: wrist_l}
