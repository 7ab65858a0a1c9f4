# wearaid on the wearable: the real eyepiece, the real sound card, the belt on its udev name.
# Every key is documented in the dataclass that loads it (wearaid/*/config.py); check a tuned
# copy with `wearaid config check FILE` before putting it on the device.

camera:
  backend: opencv
  calibration: /etc/wearaid/calibration.yaml
  opencv:
    source: /dev/video0          # side-by-side UVC stereo camera (or the left of two)
    right_source: ""             # e.g. /dev/video2 for two separate cameras
    swap_eyes: false
    width_px: 0                  # 0 keeps the device's size (side by side: both halves)
    height_px: 0
    fps: 0.0
    fourcc: ""                   # e.g. MJPG for full rate over USB 2
    read_timeout_s: 2.0
    max_skew_s: 0.010
    max_dropped_pairs: 30
    buffer_frames: 1
  replay: {path: "", right_path: "", realtime: true, fps: 0.0}
  record: {png_compression: 1, progress_every_frames: 30}
  calibrate:
    min_views: 8
    subpix_window_px: 5
    subpix_max_iterations: 50
    subpix_epsilon_px: 0.001
    refine_intrinsics: true
    rational_model: false
    fix_k3: false
    max_rms_px: 1.0
    max_row_error_px: 1.0
    video_frame_step: 15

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
