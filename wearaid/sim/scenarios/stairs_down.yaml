name: stairs_down
description: three steep steps down (19 cm risers, 28 cm treads), walked down
walk:
  speed_mps: 0.8
  duration_s: 10
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 6}
ground: {height_m: 0.0, texture: tiles}
objects:
  - {type: stairs, x: [-1.5, 1.5], z_start: 5.5, steps: 3, riser_m: 0.19, tread_m: 0.28,
     direction: down, landing_m: 8.0, texture: concrete}
expect:
  - {type: stairs_down, at: [-1.0, 5.5], to: [1.0, 5.5], height_m: -0.57, steps: 3, riser_m: 0.19,
     tread_m: 0.28}
