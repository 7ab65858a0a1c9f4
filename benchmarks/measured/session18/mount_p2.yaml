extends: ../../../config/sim.yaml
sim:
  noise:
    imu_mount_error_deg: [2.0, 0.0]
