extends: delay3.yaml
depth:
  align_rows: false
