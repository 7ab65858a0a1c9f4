name: flat_sidewalk
description: a straight concrete sidewalk with nothing in the way (no hazard)
walk:
  speed_mps: 1.0
  duration_s: 8
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 8}
ground: {height_m: 0.0, texture: asphalt}
objects:
  - {type: level, x: [-1.5, 1.5], z: [-2, 40], height_m: 0.0, texture: concrete}
lighting:
  shadows:
    - {type: building, from: [-6, -5], to: [-6, 40], height_m: 6.5}
expect: []
