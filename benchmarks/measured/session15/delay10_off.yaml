extends: delay10.yaml
depth:
  align_rows: false
