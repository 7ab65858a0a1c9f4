extends: ../../../config/sim.yaml
sim:
  noise:
    exposure_ms: 10.0
