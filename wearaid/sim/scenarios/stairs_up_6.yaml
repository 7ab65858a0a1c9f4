name: stairs_up_6
description: six low steps up (15 cm risers, 33 cm treads) to a stone terrace
walk:
  speed_mps: 0.8
  duration_s: 12
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 8}
ground: {height_m: 0.0, texture: concrete}
objects:
  - {type: stairs, x: [-2.0, 2.0], z_start: 5.0, steps: 6, riser_m: 0.15, tread_m: 0.33,
     direction: up, landing_m: 5.0, texture: concrete, side_texture: plaster}
lighting:
  sun_elevation_deg: 55
  sun_azimuth_deg: 100
expect:
  - {type: stairs_up, at: [-1.0, 5.0], to: [1.0, 5.0], height_m: 0.9, steps: 6, riser_m: 0.15,
     tread_m: 0.33}
  # the terrace (from the sixth riser, 6.65 m) ends 5 m on in a 0.9 m drop; the walk stops
  # 2.05 m before it (12 s at 0.8 m/s), so the drop must be warned of on the way
  - {type: drop_off, at: [-1.0, 11.65], to: [1.0, 11.65], height_m: -0.9}
