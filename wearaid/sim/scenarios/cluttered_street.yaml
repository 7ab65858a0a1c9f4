name: cluttered_street
description: a busy sidewalk - a bin, a sign post, a low sign, a tree's shadow - ending at a curb down
camera: {pitch_deg: 25}
walk:
  speed_mps: 1.0
  duration_s: 10
  start: [0.0, 0.0]
  turns: [{at_s: 1.5, heading_deg: 8}, {at_s: 3.5, heading_deg: 0}]
  stop_after_m: 6.5
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 8}
ground: {height_m: 0.0, texture: concrete}
objects:
  - {type: box, min: [-0.75, 0.0, 4.0], max: [-0.25, 0.9, 4.5], texture: metal}
  - {type: pole, at: [0.45, 5.5], radius_m: 0.05, height_m: 2.6}
  - {type: overhang, min: [-0.4, 1.65, 7.0], max: [0.5, 1.95, 7.05], texture: paint}
  - {type: pole, at: [0.55, 7.02], radius_m: 0.04, height_m: 2.0}
  - {type: wall, from: [-2.5, 30], to: [-2.5, -3], height_m: 6.0, texture: plaster}
  - {type: level, x: [-2.5, 8], z: [10.0, 30], height_m: -0.15, texture: asphalt,
     side_texture: paint}
lighting:
  sun_azimuth_deg: 120
  sun_elevation_deg: 40
  shadows:
    - {type: canopy, at: [6.2, 2.7], radius_m: 2.0, height_m: 5.5, density: 0.7}
expect:
  - {type: obstacle, at: [-0.5, 4.0], to: [-0.25, 4.0], height_m: 0.9}
  - {type: obstacle, at: [0.45, 5.45], height_m: 2.6}
  - {type: head_obstacle, at: [-0.4, 7.0], to: [0.5, 7.0], height_m: 1.65}
  - {type: step_down, at: [-1.0, 10.0], to: [1.0, 10.0], height_m: -0.15}
