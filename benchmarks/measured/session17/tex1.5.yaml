extends: /work/main/config/sim.yaml
depth:
  texture_threshold: 1.5
