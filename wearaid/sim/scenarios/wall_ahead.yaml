name: wall_ahead
description: a brick wall across the path at the end of an alley; the walker halts 1.5 m before it
walk:
  speed_mps: 1.0
  duration_s: 8
  stop_after_m: 4.5
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 8}
ground: {height_m: 0.0, texture: asphalt}
objects:
  - {type: wall, from: [-4, 6.0], to: [4, 6.0], height_m: 2.5, texture: brick}
expect:
  - {type: wall, at: [-1.0, 6.0], to: [1.0, 6.0], height_m: 2.5}
