extends: ../../../config/sim.yaml
sim:
  noise:
    exposure_ms: 5.0
