name: step_down
description: a single 18 cm step down from a tiled terrace to a concrete path
walk:
  speed_mps: 1.0
  duration_s: 8
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 8}
ground: {height_m: 0.0, texture: tiles}
objects:
  - {type: level, x: [-4, 4], z: [5.8, 25], height_m: -0.18, texture: concrete}
expect:
  - {type: step_down, at: [-1.0, 5.8], to: [1.0, 5.8], height_m: -0.18}
