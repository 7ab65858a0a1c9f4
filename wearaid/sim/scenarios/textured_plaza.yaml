name: textured_plaza
description: a hazard-free plaza of brick pavers, grass and tiles under strong tree and building shadows
walk:
  speed_mps: 1.0
  duration_s: 8
  heading_deg: 0
  turns: [{at_s: 4.0, heading_deg: 15}]
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 10}
ground: {height_m: 0.0, texture: brick}
objects:
  - {type: level, x: [-6, -1.2], z: [2, 14], height_m: 0.0, texture: grass}
  - {type: level, x: [1.5, 8], z: [6, 20], height_m: 0.0, texture: tiles}
lighting:
  sun_elevation_deg: 35
  sun_azimuth_deg: -100
  shadows:
    - {type: canopy, at: [-8.4, 2.5], radius_m: 3.0, height_m: 6.0, density: 0.8}
    - {type: canopy, at: [-6.0, 7.8], radius_m: 2.5, height_m: 5.0, density: 0.7}
    - {type: building, from: [-9, -5], to: [-9, 40], height_m: 7}
expect: []
