name: curb_down_oblique
description: a 15 cm curb down to the road, crossed at 20 degrees
walk:
  speed_mps: 1.0
  duration_s: 8
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 6}
ground: {height_m: 0.0, texture: concrete}
objects:
  # yawed 20 degrees about the middle of its near edge, (0, 5.5)
  - {type: level, x: [-8, 8], z: [5.5, 30], height_m: -0.15, yaw_deg: 20, texture: asphalt}
expect:
  - {type: step_down, at: [-1.41, 6.01], to: [1.41, 4.99], height_m: -0.15}
