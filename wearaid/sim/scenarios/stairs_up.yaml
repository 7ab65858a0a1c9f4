name: stairs_up
description: four concrete steps up (17 cm risers, 30 cm treads), walked up
walk:
  speed_mps: 0.8
  duration_s: 10
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 6}
ground: {height_m: 0.0, texture: asphalt}
objects:
  - {type: stairs, x: [-1.5, 1.5], z_start: 5.5, steps: 4, riser_m: 0.17, tread_m: 0.30,
     direction: up, landing_m: 6.0, texture: concrete, nosing_m: 0.05}
expect:
  - {type: stairs_up, at: [-1.0, 5.5], to: [1.0, 5.5], height_m: 0.68, steps: 4, riser_m: 0.17,
     tread_m: 0.30}
