# Adult reference values for dqtool's standard measurements, in millimetres. Generated: do not edit;
# regenerate with `python -m dqtool.individualize.reference ansur2-percentiles.csv` (see reference.py).
source: "ANSUR II, 2012 US Army Anthropometric Survey (Natick Soldier Research, Development and Engineering Center), public working databases: 4,082 men, 1,986 women; unweighted percentiles"
measurements:
  stature:
    ansur: "stature"
    source: "ANSUR II stature: women's p1 to men's p99"
    low: 1482.6
    high: 1927.0
    male: {p1: 1601.6, p5: 1648.0, p50: 1755.0, p95: 1870.0, p99: 1927.0}
    female: {p1: 1482.6, p5: 1525.0, p50: 1626.0, p95: 1740.0, p99: 1777.6}
  upper_arm_length:
    ansur: "acromionradialelength"
    source: "ANSUR II acromionradialelength: women's p1 to men's p99"
    low: 271.0
    high: 377.0
    male: {p1: 296.0, p5: 307.0, p50: 335.0, p95: 365.0, p99: 377.0}
    female: {p1: 271.0, p5: 283.2, p50: 311.0, p95: 340.0, p99: 352.3}
  forearm_length:
    ansur: "radialestylionlength"
    source: "ANSUR II radialestylionlength: women's p1 to men's p99"
    low: 209.8
    high: 308.0
    male: {p1: 235.0, p5: 244.0, p50: 267.0, p95: 295.0, p99: 308.0}
    female: {p1: 209.8, p5: 218.0, p50: 240.5, p95: 268.0, p99: 279.0}
  hand_length:
    ansur: "handlength"
    source: "ANSUR II handlength: women's p1 to men's p99"
    low: 160.0
    high: 218.0
    male: {p1: 172.0, p5: 177.0, p50: 193.0, p95: 210.0, p99: 218.0}
    female: {p1: 160.0, p5: 165.0, p50: 180.0, p95: 199.0, p99: 207.0}
  thigh_length:
    ansur: "trochanterionheight - kneeheightmidpatella"
    source: "ANSUR II trochanterionheight - kneeheightmidpatella: women's p1 to men's p99 (difference of percentiles: approximate)"
    low: 355.8
    high: 465.8
    male: {p1: 367.0, p5: 381.0, p50: 412.0, p95: 449.0, p99: 465.8}
    female: {p1: 355.8, p5: 366.2, p50: 396.0, p95: 426.0, p99: 438.8}
  shank_length:
    ansur: "kneeheightmidpatella - lateralmalleolusheight"
    source: "ANSUR II kneeheightmidpatella - lateralmalleolusheight: women's p1 to men's p99 (difference of percentiles: approximate)"
    low: 339.0
    high: 469.2
    male: {p1: 368.0, p5: 379.0, p50: 414.0, p95: 453.0, p99: 469.2}
    female: {p1: 339.0, p5: 354.0, p50: 385.0, p95: 422.0, p99: 438.2}
  foot_length:
    ansur: "footlength"
    source: "ANSUR II footlength: women's p1 to men's p99"
    low: 219.0
    high: 302.0
    male: {p1: 242.0, p5: 250.0, p50: 271.0, p95: 293.0, p99: 302.0}
    female: {p1: 219.0, p5: 226.0, p50: 246.0, p95: 267.8, p99: 276.0}
  upper_arm_girth:
    ansur: "bicepscircumferenceflexed"
    source: "ANSUR II bicepscircumferenceflexed: women's p1 to men's p99"
    low: 244.0
    high: 448.0
    male: {p1: 280.0, p5: 303.0, p50: 357.0, p95: 418.0, p99: 448.0}
    female: {p1: 244.0, p5: 259.0, p50: 304.0, p95: 360.0, p99: 388.0}
  forearm_girth:
    ansur: "forearmcircumferenceflexed"
    source: "ANSUR II forearmcircumferenceflexed: women's p1 to men's p99"
    low: 225.0
    high: 365.0
    male: {p1: 263.0, p5: 275.0, p50: 310.0, p95: 347.9, p99: 365.0}
    female: {p1: 225.0, p5: 235.0, p50: 263.0, p95: 296.0, p99: 312.2}
  wrist_girth:
    ansur: "wristcircumference"
    source: "ANSUR II wristcircumference: women's p1 to men's p99"
    low: 138.0
    high: 198.0
    male: {p1: 156.0, p5: 162.0, p50: 176.0, p95: 191.0, p99: 198.0}
    female: {p1: 138.0, p5: 142.2, p50: 154.0, p95: 168.0, p99: 174.0}
  thigh_girth:
    ansur: "thighcircumference"
    source: "ANSUR II thighcircumference: women's p1 to men's p99"
    low: 495.0
    high: 774.0
    male: {p1: 497.0, p5: 532.0, p50: 624.0, p95: 723.0, p99: 774.0}
    female: {p1: 495.0, p5: 527.0, p50: 613.0, p95: 711.0, p99: 757.0}
  knee_girth:
    ansur: "calfcircumference"
    source: "no ANSUR II variable: calf girth percentiles; wide range from women's p1 calf girth to halfway between men's p99 calf and thigh girths"
    low: 312.7
    high: 620.5
    male: {p1: 329.8, p5: 346.0, p50: 392.0, p95: 443.0, p99: 467.0}
    female: {p1: 312.7, p5: 328.0, p50: 372.0, p95: 423.0, p99: 452.0}
  calf_girth:
    ansur: "calfcircumference"
    source: "ANSUR II calfcircumference: women's p1 to men's p99"
    low: 312.7
    high: 467.0
    male: {p1: 329.8, p5: 346.0, p50: 392.0, p95: 443.0, p99: 467.0}
    female: {p1: 312.7, p5: 328.0, p50: 372.0, p95: 423.0, p99: 452.0}
  ankle_girth:
    ansur: "anklecircumference"
    source: "ANSUR II anklecircumference: women's p1 to men's p99"
    low: 185.0
    high: 268.0
    male: {p1: 198.0, p5: 206.0, p50: 228.0, p95: 254.0, p99: 268.0}
    female: {p1: 185.0, p5: 193.0, p50: 215.0, p95: 242.0, p99: 255.0}
  neck_girth:
    ansur: "neckcircumference"
    source: "ANSUR II neckcircumference: women's p1 to men's p99"
    low: 291.0
    high: 467.2
    male: {p1: 346.0, p5: 360.0, p50: 395.0, p95: 443.0, p99: 467.2}
    female: {p1: 291.0, p5: 302.0, p50: 328.0, p95: 363.0, p99: 384.2}
