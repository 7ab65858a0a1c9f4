extends: /work/main/config/sim.yaml
sim:
  noise: {jpeg_quality: 75}
depth:
  texture_threshold: 1.5
