extends: delay10.yaml
depth:
  align_every_frames: 1
  align_history: 1
