name: ramp
description: a 1:12 concrete ramp up 25 cm to a raised walkway (walkable, no hazard)
walk:
  speed_mps: 1.0
  duration_s: 9
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 6}
ground: {height_m: 0.0, texture: asphalt}
objects:
  - {type: ramp, x: [-3, 3], z: [5.0, 8.0], rise_m: 0.25, texture: concrete}
  - {type: level, x: [-3, 3], z: [8.0, 30], height_m: 0.25, texture: concrete}
expect: []
