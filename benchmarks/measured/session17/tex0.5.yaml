extends: /work/main/config/sim.yaml
depth:
  texture_threshold: 0.5
