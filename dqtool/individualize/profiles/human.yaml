schema: dqtool-profile/1
name: human
description: "dqtool's built-in human template (dqtool template human): pelvis, spine, chest, neck, head, clavicles, shoulders, elbows, wrists, hips, knees, ankles, feet"
measurements:
  stature: {kind: height}
  upper_arm_length:
    kind: length
    left: {from: shoulder_l, to: elbow_l}
    right: {from: shoulder_r, to: elbow_r}
  forearm_length:
    kind: length
    left: {from: elbow_l, to: wrist_l}
    right: {from: elbow_r, to: wrist_r}
  hand_length:
    kind: length
    left: {from: wrist_l, to: hand_end_l}
    right: {from: wrist_r, to: hand_end_r}
  thigh_length:
    kind: length
    left: {from: hip_l, to: knee_l}
    right: {from: hip_r, to: knee_r}
  shank_length:
    kind: length
    left: {from: knee_l, to: ankle_l}
    right: {from: knee_r, to: ankle_r}
  foot_length:
    kind: extent
    horizontal: true
    left: {from: ankle_l, to: toe_end_l}
    right: {from: ankle_r, to: toe_end_r}
  upper_arm_girth:
    kind: girth
    at: 0.5
    left: {from: shoulder_l, to: elbow_l}
    right: {from: shoulder_r, to: elbow_r}
  forearm_girth:
    kind: girth
    at: 0.25
    left: {from: elbow_l, to: wrist_l}
    right: {from: elbow_r, to: wrist_r}
  wrist_girth:
    kind: girth
    at: 0.95
    left: {from: elbow_l, to: wrist_l}
    right: {from: elbow_r, to: wrist_r}
  thigh_girth:
    kind: girth
    at: 0.15
    left: {from: hip_l, to: knee_l}
    right: {from: hip_r, to: knee_r}
  knee_girth:
    kind: girth
    at: 0.0
    left: {from: knee_l, to: ankle_l}
    right: {from: knee_r, to: ankle_r}
  calf_girth:
    kind: girth
    at: 0.3
    left: {from: knee_l, to: ankle_l}
    right: {from: knee_r, to: ankle_r}
  ankle_girth:
    kind: girth
    at: 0.85
    left: {from: knee_l, to: ankle_l}
    right: {from: knee_r, to: ankle_r}
  neck_girth: {kind: girth, from: neck, to: head, at: 0.5}
