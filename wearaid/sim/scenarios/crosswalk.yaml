name: crosswalk
description: a zebra crossing on a flat road - painted stripes that look like stairs (no hazard)
walk:
  speed_mps: 1.0
  duration_s: 8
  head: {bob_m: 0.02, pitch_deg: 3, roll_deg: 2, yaw_deg: 8}
ground: {height_m: 0.0, texture: asphalt}
objects:
  # stripes 0.5 m deep every 1.0 m, flush with the road
  - {type: level, x: [-3.0, 3.0], z: [3.0, 3.5], height_m: 0.0, texture: paint}
  - {type: level, x: [-3.0, 3.0], z: [4.0, 4.5], height_m: 0.0, texture: paint}
  - {type: level, x: [-3.0, 3.0], z: [5.0, 5.5], height_m: 0.0, texture: paint}
  - {type: level, x: [-3.0, 3.0], z: [6.0, 6.5], height_m: 0.0, texture: paint}
  - {type: level, x: [-3.0, 3.0], z: [7.0, 7.5], height_m: 0.0, texture: paint}
  - {type: level, x: [-3.0, 3.0], z: [8.0, 8.5], height_m: 0.0, texture: paint}
  - {type: level, x: [-3.0, 3.0], z: [9.0, 9.5], height_m: 0.0, texture: paint}
lighting:
  sun_elevation_deg: 50
  sun_azimuth_deg: 160
expect: []
