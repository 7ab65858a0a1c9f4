# wearaid on the wearable: the real eyepiece, the real sound card, the belt on its udev name.
# Every key is documented in the dataclass that loads it (wearaid/*/config.py); check a tuned
# copy with `wearaid config check FILE` before putting it on the device.

camera:
  backend: opencv
  calibration: /etc/wearaid/calibration.yaml

imu:
  backend: none

sim:
  rig: {width_px: 320, height_px: 240, hfov_deg: 66.0, baseline_m: 0.12, fps: 15.0}
  camera_height_m: 1.65
  pitch_deg: 30.0
  seed: 0
  scenario: cluttered_street

depth:
  num_disparities: 64
  min_disparity: 0
  block_size: 5
  p1_per_channel: 8
  p2_per_channel: 32
  uniqueness_ratio: 10
  disp12_max_diff: 1
  pre_filter_cap: 31
  speckle_window_size: 100
  speckle_range: 2
  mode: sgbm_3way
  min_range_m: 0.3
  max_range_m: 6.0

planes:
  method: tensor_voting
  voxel_size_m: 0.1

hazards:
  corridor_half_width_m: 0.6

cues:
  max_concurrent: 2

audio:
  backend: simpleaudio
  sample_rate_hz: 44100

belt:
  port: /dev/wearaid-belt
  motors: 8
