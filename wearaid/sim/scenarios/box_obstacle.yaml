name: box_obstacle
description: a wooden crate left on the sidewalk; the walker halts 1.2 m before it
walk:
  speed_mps: 1.0
  duration_s: 8
  stop_after_m: 4.3
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 8}
ground: {height_m: 0.0, texture: concrete}
objects:
  - {type: box, min: [-0.35, 0.0, 5.5], max: [0.35, 0.6, 6.0], yaw_deg: 10, texture: wood}
expect:
  - {type: obstacle, at: [-0.3, 5.5], to: [0.3, 5.5], height_m: 0.6}
