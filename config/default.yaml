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
  # A pyserial URL or device path (the udev rule's stable name), or `emulator` (sim.yaml).
  port: /dev/wearaid-belt
  motors: 8                      # motor 0 front centre, increasing clockwise seen from above
  link:                          # firmware_bridge/PROTOCOL.md, "Timing"; belt fail-safe 0.5 s
    baudrate: 115200
    heartbeat_period_s: 0.1
    ack_timeout_s: 0.1
    retries: 2
    connect_timeout_s: 3.0
    reconnect_initial_s: 0.05
    reconnect_max_s: 0.8
  policy:
    max_hazards: 2
    min_confidence: 0.5
    near_m: 0.5                  # nearer: max_intensity, near_period_s
    far_m: 4.0                   # farther: not signalled; at far_m: min_intensity, far_period_s
    max_intensity: 1.0
    min_intensity: 0.35
    near_period_s: 0.15
    far_period_s: 0.6
    blend_two_motors: true
    blend_min_share: 0.2
    min_resend_interval_s: 0.3
    intensity_step: 0.1
    period_step_s: 0.05
  patterns:                      # one warning burst per hazard type
    drop_off: {pulses: 4, duty: 0.7, period_scale: 0.75, intensity_scale: 1.0, repeat_interval_s: 1.5}
    step_down: {pulses: 3, duty: 0.6, period_scale: 0.9, intensity_scale: 1.0, repeat_interval_s: 2.0}
    stairs_down: {pulses: 5, duty: 0.6, period_scale: 0.6, intensity_scale: 1.0, repeat_interval_s: 2.0}
    step_up: {pulses: 2, duty: 0.4, period_scale: 1.0, intensity_scale: 0.8, repeat_interval_s: 2.0}
    stairs_up: {pulses: 4, duty: 0.4, period_scale: 0.6, intensity_scale: 0.8, repeat_interval_s: 2.0}
    obstacle: {pulses: 3, duty: 0.3, period_scale: 1.0, intensity_scale: 0.9, repeat_interval_s: 2.0}
    head_obstacle: {pulses: 4, duty: 0.3, period_scale: 0.6, intensity_scale: 1.0, repeat_interval_s: 2.0}
    wall: {pulses: 1, duty: 0.8, period_scale: 1.5, intensity_scale: 0.6, repeat_interval_s: 3.0}
  vision_offline: {intensity: 0.5, on_s: 0.6, off_s: 0.4, pulses: 2, repeat_interval_s: 5.0}
