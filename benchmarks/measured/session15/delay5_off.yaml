extends: delay5.yaml
depth:
  align_rows: false
