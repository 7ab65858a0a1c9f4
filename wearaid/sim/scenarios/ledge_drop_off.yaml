name: ledge_drop_off
description: the edge of a 90 cm loading platform; the walker halts 2 m before it
walk:
  speed_mps: 1.0
  duration_s: 8
  stop_after_m: 3.5
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 8}
ground: {height_m: 0.0, texture: concrete}
objects:
  - {type: level, x: [-10, 10], z: [5.5, 40], height_m: -0.9, texture: asphalt,
     side_texture: concrete, edge_paint_m: 0.15}
expect:
  - {type: drop_off, at: [-1.0, 5.5], to: [1.0, 5.5], height_m: -0.9}
