name: stairs_down_5
description: five shallow steps down (13 cm risers, 35 cm treads) into a sunken square
walk:
  speed_mps: 0.8
  duration_s: 10
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 8}
ground: {height_m: 0.0, texture: concrete}
objects:
  - {type: stairs, x: [-2.5, 2.5], z_start: 6.0, steps: 5, riser_m: 0.13, tread_m: 0.35,
     direction: down, landing_m: 8.0, texture: concrete, side_texture: brick, nosing_m: 0.05}
lighting:
  shadows:
    - {type: building, from: [-7, -5], to: [-7, 40], height_m: 8}
expect:
  - {type: stairs_down, at: [-1.0, 6.0], to: [1.0, 6.0], height_m: -0.65, steps: 5, riser_m: 0.13,
     tread_m: 0.35}
