extends: ../../../config/sim.yaml
sim:
  noise:
    right_misalignment_deg: [0.0, 0.0, -0.9]
