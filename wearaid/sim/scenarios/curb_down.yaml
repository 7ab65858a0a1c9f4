name: curb_down
description: stepping off the sidewalk down a 15 cm painted curb onto the road
walk:
  speed_mps: 1.0
  duration_s: 8
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 7}
ground: {height_m: 0.0, texture: concrete}
objects:
  - {type: level, x: [-6, 6], z: [5.5, 30], height_m: -0.15, texture: asphalt, side_texture: paint,
     edge_paint_m: 0.1}
lighting:
  sun_azimuth_deg: 150
  shadows:
    - {type: canopy, at: [2.0, -0.83], radius_m: 2.5, height_m: 5.0, density: 0.75}
expect:
  - {type: step_down, at: [-1.0, 5.5], to: [1.0, 5.5], height_m: -0.15}
