extends: /work/main/config/sim.yaml
sim:
  noise: {sensor_sigma: 1.0}
planes:
  clustering: {up_correction_max_deg: 3.0}
