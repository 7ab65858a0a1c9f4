name: overhang
description: a shop sign at head height (1.6 m to 1.8 m) with free space under it
camera: {pitch_deg: 20}
walk:
  speed_mps: 1.0
  duration_s: 8
  stop_after_m: 4.0
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 8}
ground: {height_m: 0.0, texture: concrete}
objects:
  - {type: overhang, min: [-0.7, 1.6, 5.5], max: [0.7, 1.8, 5.56], texture: metal}
  - {type: pole, at: [0.78, 5.53], radius_m: 0.04, height_m: 1.9}
expect:
  - {type: head_obstacle, at: [-0.6, 5.5], to: [0.6, 5.5], height_m: 1.6}
