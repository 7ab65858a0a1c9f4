name: curb_up
description: crossing a road and stepping up a 15 cm painted curb onto the sidewalk
walk:
  speed_mps: 1.0
  duration_s: 8
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 7}
ground: {height_m: 0.0, texture: asphalt}
objects:
  - {type: level, x: [-6, 6], z: [5.5, 20], height_m: 0.15, texture: concrete, side_texture: paint}
expect:
  - {type: step_up, at: [-1.0, 5.5], to: [1.0, 5.5], height_m: 0.15}
