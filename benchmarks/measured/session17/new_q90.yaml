extends: /work/main/config/sim.yaml
sim:
  noise: {jpeg_quality: 90}
