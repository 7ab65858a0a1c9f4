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
  # Start the belt emulator (python -m firmware_bridge.emulator --pty) and connect to it.
  port: emulator
