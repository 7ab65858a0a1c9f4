# the right camera turned 0.1 deg about its y axis (yaw) since calibration: a constant disparity offset
extends: ../../../config/sim.yaml
sim:
  noise:
    right_misalignment_deg: [0.0, 0.1, 0.0]
