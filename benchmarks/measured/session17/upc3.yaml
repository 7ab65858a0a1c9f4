extends: /work/main/config/sim.yaml
planes:
  clustering: {up_correction_max_deg: 3.0}
