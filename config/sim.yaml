# wearaid on simulated hardware: the rendered eyepiece, sound written to WAV, the belt emulator.
extends: default.yaml

camera:
  backend: sim
  calibration: ""

imu:
  backend: sim

audio:
  backend: wav

belt:
  port: emulator
