schema: dqtool-profile/1
name: leg
description: "dqtool's built-in leg template (dqtool template leg): a left leg from the hip to the toes"
measurements:
  thigh_length:
    kind: length
    left: {from: hip_l, to: knee_l}
  shank_length:
    kind: length
    left: {from: knee_l, to: ankle_l}
  foot_length:
    kind: extent
    horizontal: true
    left: {from: ankle_l, to: toe_end_l}
  thigh_girth:
    kind: girth
    at: 0.15
    left: {from: hip_l, to: knee_l}
  knee_girth:
    kind: girth
    at: 0.0
    left: {from: knee_l, to: ankle_l}
  calf_girth:
    kind: girth
    at: 0.3
    left: {from: knee_l, to: ankle_l}
  ankle_girth:
    kind: girth
    at: 0.85
    left: {from: knee_l, to: ankle_l}
