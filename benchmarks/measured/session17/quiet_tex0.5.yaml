extends: /work/main/config/sim.yaml
sim:
  noise: {sensor_sigma: 1.0}
depth:
  texture_threshold: 0.5
