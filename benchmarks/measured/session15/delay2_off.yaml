extends: delay2.yaml
depth:
  align_rows: false
