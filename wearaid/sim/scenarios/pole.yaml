name: pole
description: a lamp post in the middle of the sidewalk; the walker halts 1.2 m before it
walk:
  speed_mps: 1.0
  duration_s: 8
  stop_after_m: 4.8
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 8}
ground: {height_m: 0.0, texture: concrete}
objects:
  - {type: pole, at: [0.2, 6.0], radius_m: 0.07, height_m: 4.0, texture: metal}
expect:
  - {type: obstacle, at: [0.2, 5.93], height_m: 4.0}
