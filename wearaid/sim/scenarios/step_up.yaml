name: step_up
description: a single 17 cm step up onto a tiled forecourt
walk:
  speed_mps: 1.0
  duration_s: 8
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 8}
ground: {height_m: 0.0, texture: concrete}
objects:
  - {type: level, x: [-4, 4], z: [6.0, 25], height_m: 0.17, texture: tiles, side_texture: concrete}
lighting:
  sun_elevation_deg: 30
  sun_azimuth_deg: -60
expect:
  - {type: step_up, at: [-1.0, 6.0], to: [1.0, 6.0], height_m: 0.17}
