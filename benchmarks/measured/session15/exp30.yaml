extends: ../../../config/sim.yaml
sim:
  noise:
    exposure_ms: 30.0
