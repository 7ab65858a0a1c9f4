extends: ../../../config/sim.yaml
sim:
  noise:
    right_delay_ms: 5.0
