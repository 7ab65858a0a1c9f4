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
    fourcc: ""                   # e.g. YUYV (uncompressed); MJPG's JPEG costs depth accuracy
    read_timeout_s: 2.0
    max_skew_s: 0.010
    max_dropped_pairs: 30
    buffer_frames: 1
  replay: {path: "", right_path: "", realtime: true, prefer_recorded_calibration: true, fps: 0.0}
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
  # none: up is estimated from each cloud (on a flight's approach it can be 20 deg off: see the
  # README, "The IMU"). A wearable with an IIO accelerometer/gyroscope should say, e.g.:
  #   backend: iio
  #   iio: {device: bmi160, camera_from_imu: [[0, -1, 0], [0, 0, -1], [1, 0, 0]]}
  # and check it with `wearaid imu --config /etc/wearaid/wearaid.yaml`.
  backend: none

sim:
  rig: {width_px: 320, height_px: 240, hfov_deg: 66.0, baseline_m: 0.12, fps: 15.0}
  camera_height_m: 1.65
  pitch_deg: 30.0
  seed: 0
  scenario: cluttered_street
  realtime: true
  # what makes rendered pairs as hard as real streets (wearaid/sim/config.py documents each key,
  # and the light, render and walker sub-sections kept at their defaults here)
  noise: {sensor_sigma: 3.0, gain_right: 0.93, offset_right: 6.0, shadows: true, vignetting: 0.25,
    imu_sigma_deg: 1.0}

depth:
  num_disparities: 0           # 0: enough for points nearest_match_m away, whatever the camera
  nearest_match_m: 0.47
  min_disparity: 0
  block_size: 9
  p1_per_channel: 16
  p2_per_channel: 32
  uniqueness_ratio: 10
  disp12_max_diff: 1
  pre_filter_cap: 31
  speckle_window_size: 100
  speckle_range: 2
  texture_threshold: 0.5       # below: no texture to match (a saturated sky); real asphalt is faint
  border_margin_px: 2
  dither_px: 0.5               # two matches half a pixel apart, averaged (cancels pixel locking)
  dither_agreement_px: 1.0
  dither_flip: false           # true: the second match upside down (cancels the paths' lag toward rows above)
  fattening_reach_px: 6        # a match beside a depth edge, on the far side of the image's outline,
  fattening_jump_px: 1.0       #   carries the nearer surface's disparity: left unknown (0: off)
  fattening_jump_share: 0.15
  fattening_min_edge: 10.0
  fattening_hole_px: 8
  mode: sgbm_3way
  process_width_px: 320        # a 640x480 pair is matched at 320x240, and fine_rows of it (the next
  fine_rows: [0.45, 1.0]       #   1-3 m) again at 640x480, folded in; 0: at the camera's own size
  fine_nearest_m: 1.0
  min_range_m: 0.3
  max_range_m: 6.0

planes:
  method: tensor_voting
  voxels: {cell_px: 12, planes_per_cell: 2, min_points: 6, score_points: 16, ransac_iterations: 10,
    ransac_inlier_m: 0.015, seed: 0}
  tensor_voting: {sigma_cells: 3.0, sigma_min_m: 0.05, reach_sigmas: 2.0, max_neighbours: 24, curvature_weight: 1.7,
    passes: 2, self_weight: 1.0, confident_residual_m: 0.002, confident_self_weight: 10.0, outlier_saliency: 0.1}
  clustering: {up_correction_max_deg: 6.0, up_min_plane_points: 2000, up_step_band_m: 0.4, step_rise_m: [0.04, 0.3], up_near_range_m: 3.0,
    up_min_span_m: 0.6, up_strip_correction_max_deg: 1.0, up_fit_points: 6000, up_recluster_deg: 1.0,
    candidates: 5, angle_bin_deg: 1.0, horizontal_max_deg: 20.0, vertical_min_deg: 70.0, tilted_min_share: 0.5, tilted_prominence: 1.25,
    azimuth_bin_deg: 3.0, azimuth_window_deg: 15.0, offset_bin_m: 0.01, offset_sigma_m: 0.005, offset_sigma_max_m: 0.04,
    min_plane_separation_m: 0.035, min_upright_separation_m: 0.08, max_offset_peaks: 24,
    min_plane_points: 60, point_inlier_m: 0.03, point_inlier_max_m: 0.15, upright_snap_deg: 35.0,
    ground_straddle_m: 0.04, ground_straddle_median_m: 0.08, fill_unassigned_px: 6.0,
    edge_snap_px: 2.0, edge_snap_min_edge: 6.0, edge_snap_ratio: 1.5, edge_snap_min_run_px: 3.0, edge_snap_blur_px: 5}
  risers: {enabled: true, min_rise_m: 0.04, max_rise_m: 0.30, min_level_points: 300, min_columns: 12,
    max_gap_px: 24.0, min_run_px: 3, margin_px: 16.0,
    flight_enabled: true, flight_min_steps: 3, flight_rise_m: [0.09, 0.22], flight_tolerance_m: 0.03,
    flight_min_faces: 3, flight_face_tolerance_m: 0.08, flight_extend_steps: 4,
    flight_depth_tolerance_at_1m_m: 0.03, flight_depth_tolerance_m: 0.15,
    plateau_enabled: true, plateau_min_tilt_deg: 10.0, plateau_upright_max_deg: 60.0,
    plateau_half_window_px: 3, plateau_tolerance: 0.3, plateau_min_rows: 3, plateau_context_px: 4,
    plateau_max_depth_m: 4.5, plateau_min_below_camera_m: 0.05}
  flight_bands: {enabled: true, min_distance_m: 4.5, extend_to_m: 3.5, min_height_m: 0.04, min_rows_px: 12,
    min_rise_m: 0.25, max_correlation: -0.8, strip_px: 16, margin_px: 10, min_edge: 8.0,
    edge_share: 0.15, thin_ratio: 1.4, regular_ratio: 1.5, min_bands: 5, slope_deg: [12.0, 72.0],
    max_upright_share: 0.8, min_width_px: 24}
  prior_pitch_deg: 30.0

hazards:
  ground:
    expected_camera_height_m: 1.65
    walkable_tilt_deg: 8.0
    level_tilt_deg: 25.0
    near_band_m: 0.6
    min_points: 150
    smoothing: 0.3
    slope_min_span_m: 1.0
  rules:
    reference_width_px: 320
    corridor_half_width_m: 0.6
    max_range_m: 6.0
    min_sight_fraction: 0.2    # a frame with depth on less of its lower half is not looked at
    step_min_m: 0.04
    small_step_m: 0.08
    min_riser_points: 30
    step_max_m: 0.4
    riser_max_m: 0.25
    riser_tolerance_m: 0.04
    unseen_risers_max: 2
    level_min_width_m: 0.25
    tread_min_m: 0.18
    tread_max_m: 0.6
    stairs_min_width_m: 0.8
    stairs_slope_deg:
    - 20.0
    - 50.0
    count_min_distance_m: 1.5
    count_ground_m: 0.3
    stairs_min_correlation: 0.6
    far_flight_min_share: 0.5
    edge_bin_m: 0.1
    obstacle_min_height_m: 0.15
    obstacle_noise_m: 0.012
    obstacle_min_extent_m: 0.12
    obstacle_min_vertical_share: 0.3
    obstacle_min_size_m: 0.1
    obstacle_max_height_m: 1.2
    head_max_height_m: 2.1
    head_clearance_m: 0.4
    cell_m: 0.1
    min_cell_points: 4
    min_obstacle_points: 40
    wall_min_width_m: 1.0
    wall_min_height_m: 1.0
    void_max_edge_m: 4.0
    void_depth_m: 0.8
    void_max_points: 30
  tracking:
    gate_m: 0.6
    gate_per_m: 0.12
    merge_m: 0.6
    confirm_hits: 3
    confirm_hits_fall: 2
    confirm_hits_head_near: 4
    head_near_m: 3.0
    fall_fast_min_m: 0.08
    confirm_window: 6
    count_window: 9
    flight_obstacle_rise_m: 0.25
    hold_s: 1.2
    position_gain: 0.5
    velocity_gain: 0.2
    max_speed_mps: 2.5

cues:
  max_concurrent: 2
  min_confidence: 0.5
  recue_bearing_deg: 30.0
  forget_after_s: 5.0
  spatial:
    head_radius_m: 0.0875
    speed_of_sound_mps: 343.0
    bearing_bin_deg: 15.0
    max_bearing_deg: 90.0
    shadow_alpha_min: 0.1
    shadow_theta_min_deg: 150.0
    pad_ms: 2.0
  speech:
    enabled: true
    command: espeak-ng
    voice: en
    words_per_minute: 175
    gain_db: -9.0
    timeout_s: 10.0
    trim_below_db: -45.0
  profiles:
    step_up:
      earcon:
        waveform: triangle
        base_frequency_hz: 520.0
        pattern_ms: [50.0, 30.0, 70.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -12.0
      urgency:
        distances_m: [4.0, 2.5, 1.5, 0.8]
        rate_hz: [2.0, 3.0, 4.0, 6.0]
        pitch_factor: [1.0, 1.12, 1.26, 1.5]
        level_db: [-9.0, -6.0, -3.0, 0.0]
      burst_s: 0.6
      repeat_interval_s: 2.0
      elevation_pitch_factor: 1.0
      phrase: step up
    step_down:
      earcon:
        waveform: square
        base_frequency_hz: 330.0
        pattern_ms: [70.0, 30.0, 50.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -12.0
      urgency:
        distances_m: [4.0, 2.5, 1.5, 0.8]
        rate_hz: [2.0, 3.0, 4.0, 6.0]
        pitch_factor: [1.0, 1.12, 1.26, 1.5]
        level_db: [-9.0, -6.0, -3.0, 0.0]
      burst_s: 0.6
      repeat_interval_s: 2.0
      elevation_pitch_factor: 1.0
      phrase: step down
    stairs_up:
      earcon:
        waveform: triangle
        base_frequency_hz: 520.0
        pattern_ms: [30.0, 20.0, 30.0, 20.0, 30.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -12.0
      urgency:
        distances_m: [4.0, 2.5, 1.5, 0.8]
        rate_hz: [2.0, 3.0, 4.0, 6.0]
        pitch_factor: [1.0, 1.12, 1.26, 1.5]
        level_db: [-9.0, -6.0, -3.0, 0.0]
      burst_s: 0.6
      repeat_interval_s: 2.0
      elevation_pitch_factor: 1.0
      phrase: stairs up
    stairs_down:
      earcon:
        waveform: square
        base_frequency_hz: 330.0
        pattern_ms: [30.0, 20.0, 30.0, 20.0, 30.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -12.0
      urgency:
        distances_m: [5.0, 3.0, 1.8, 1.0]
        rate_hz: [2.0, 3.0, 4.0, 6.0]
        pitch_factor: [1.0, 1.12, 1.26, 1.5]
        level_db: [-9.0, -6.0, -3.0, 0.0]
      burst_s: 0.6
      repeat_interval_s: 2.0
      elevation_pitch_factor: 1.0
      phrase: stairs down
    drop_off:
      earcon:
        waveform: square
        base_frequency_hz: 220.0
        pattern_ms: [100.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -10.0
      urgency:
        distances_m: [5.0, 3.0, 1.8, 1.0]
        rate_hz: [2.0, 3.0, 4.0, 6.0]
        pitch_factor: [1.0, 1.12, 1.26, 1.5]
        level_db: [-9.0, -6.0, -3.0, 0.0]
      burst_s: 0.6
      repeat_interval_s: 1.5
      elevation_pitch_factor: 1.0
      phrase: drop off
    obstacle:
      earcon:
        waveform: sine
        base_frequency_hz: 440.0
        pattern_ms: [50.0, 40.0, 50.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -12.0
      urgency:
        distances_m: [4.0, 2.5, 1.5, 0.8]
        rate_hz: [2.0, 3.0, 4.0, 6.0]
        pitch_factor: [1.0, 1.12, 1.26, 1.5]
        level_db: [-9.0, -6.0, -3.0, 0.0]
      burst_s: 0.6
      repeat_interval_s: 2.0
      elevation_pitch_factor: 1.0
      phrase: obstacle
    head_obstacle:
      earcon:
        waveform: sine
        base_frequency_hz: 700.0
        pattern_ms: [40.0, 30.0, 40.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -12.0
      urgency:
        distances_m: [4.0, 2.5, 1.5, 0.8]
        rate_hz: [2.0, 3.0, 4.0, 6.0]
        pitch_factor: [1.0, 1.12, 1.26, 1.5]
        level_db: [-9.0, -6.0, -3.0, 0.0]
      burst_s: 0.6
      repeat_interval_s: 2.0
      elevation_pitch_factor: 1.3
      phrase: head high
    wall:
      earcon:
        waveform: noise
        base_frequency_hz: 2500.0
        pattern_ms: [120.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -15.0
      urgency:
        distances_m: [4.0, 2.5, 1.5, 0.8]
        rate_hz: [2.0, 3.0, 4.0, 6.0]
        pitch_factor: [1.0, 1.12, 1.26, 1.5]
        level_db: [-9.0, -6.0, -3.0, 0.0]
      burst_s: 0.6
      repeat_interval_s: 3.0
      elevation_pitch_factor: 1.0
      phrase: wall
    system_ready:
      earcon:
        waveform: sine
        base_frequency_hz: 660.0
        pattern_ms: [120.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -15.0
      urgency:
        distances_m: [1.0]
        rate_hz: [1.0]
        pitch_factor: [1.0]
        level_db: [0.0]
      burst_s: 0.2
      repeat_interval_s: 0.0
      elevation_pitch_factor: 1.0
      phrase: ready
    vision_offline:
      earcon:
        waveform: sine
        base_frequency_hz: 300.0
        pattern_ms: [120.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -15.0
      urgency:
        distances_m: [1.0]
        rate_hz: [1.0]
        pitch_factor: [1.0]
        level_db: [0.0]
      burst_s: 0.2
      repeat_interval_s: 0.0
      elevation_pitch_factor: 1.0
      phrase: vision offline
    vision_blocked:
      earcon:
        waveform: sine
        base_frequency_hz: 300.0
        pattern_ms: [120.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -15.0
      urgency:
        distances_m: [1.0]
        rate_hz: [1.0]
        pitch_factor: [1.0]
        level_db: [0.0]
      burst_s: 0.2
      repeat_interval_s: 0.0
      elevation_pitch_factor: 1.0
      phrase: vision blocked
    vision_restored:
      earcon:
        waveform: sine
        base_frequency_hz: 660.0
        pattern_ms: [120.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -15.0
      urgency:
        distances_m: [1.0]
        rate_hz: [1.0]
        pitch_factor: [1.0]
        level_db: [0.0]
      burst_s: 0.2
      repeat_interval_s: 0.0
      elevation_pitch_factor: 1.0
      phrase: vision back
    belt_offline:
      earcon:
        waveform: sine
        base_frequency_hz: 300.0
        pattern_ms: [120.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -15.0
      urgency:
        distances_m: [1.0]
        rate_hz: [1.0]
        pitch_factor: [1.0]
        level_db: [0.0]
      burst_s: 0.2
      repeat_interval_s: 0.0
      elevation_pitch_factor: 1.0
      phrase: belt offline
    belt_restored:
      earcon:
        waveform: sine
        base_frequency_hz: 660.0
        pattern_ms: [120.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -15.0
      urgency:
        distances_m: [1.0]
        rate_hz: [1.0]
        pitch_factor: [1.0]
        level_db: [0.0]
      burst_s: 0.2
      repeat_interval_s: 0.0
      elevation_pitch_factor: 1.0
      phrase: belt back
    audio_restored:
      earcon:
        waveform: sine
        base_frequency_hz: 660.0
        pattern_ms: [120.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -15.0
      urgency:
        distances_m: [1.0]
        rate_hz: [1.0]
        pitch_factor: [1.0]
        level_db: [0.0]
      burst_s: 0.2
      repeat_interval_s: 0.0
      elevation_pitch_factor: 1.0
      phrase: sound back
    imu_offline:
      earcon:
        waveform: sine
        base_frequency_hz: 300.0
        pattern_ms: [120.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -15.0
      urgency:
        distances_m: [1.0]
        rate_hz: [1.0]
        pitch_factor: [1.0]
        level_db: [0.0]
      burst_s: 0.2
      repeat_interval_s: 0.0
      elevation_pitch_factor: 1.0
      phrase: tilt sensor offline
    imu_restored:
      earcon:
        waveform: sine
        base_frequency_hz: 660.0
        pattern_ms: [120.0]
        attack_ms: 5.0
        release_ms: 15.0
        gain_db: -15.0
      urgency:
        distances_m: [1.0]
        rate_hz: [1.0]
        pitch_factor: [1.0]
        level_db: [0.0]
      burst_s: 0.2
      repeat_interval_s: 0.0
      elevation_pitch_factor: 1.0
      phrase: tilt sensor back

audio:
  backend: simpleaudio
  sample_rate_hz: 44100
  probe_s: 0.02
  mix: auto
  wav_dir: out/audio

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

daemon:
  frame_wait_s: 0.05
  camera_open_timeout_s: 10.0
  vision_timeout_s: 1.0
  imu_restored_after_s: 2.0     # IMU reads back this long before "tilt sensor back"
  sight_lost_after_s: 1.0       # frames seeing too little (hazards.rules.min_sight_fraction) this long: "vision blocked"
  sight_restored_fraction: 0.4  # the lower half's pixels with depth again
  sight_restored_after_s: 1.0   #   for this long before "vision back"
  frozen_after_s: 1.0           # the very same image this long: the camera is frozen, "vision offline"
  camera_retry_initial_s: 0.5
  camera_retry_max_s: 8.0
  audio_retry_initial_s: 0.5
  audio_retry_max_s: 8.0
  audio_offline_intensity: 0.4    # belt pattern for "no sound": every motor, short pulses
  audio_offline_on_s: 0.12
  audio_offline_off_s: 0.12
  audio_offline_pulses: 3
  audio_offline_repeat_s: 30.0
  belt_retry_initial_s: 0.5
  belt_retry_max_s: 8.0
  emulator_replug_s: 0.5         # simulated belt only: restart a dead emulator (0: never)
  watchdog_interval_s: 1.0       # and at least twice per WatchdogSec
  watchdog_max_frame_gap_s: 1.0
  watchdog_during_camera_retry: true
  status_interval_s: 5.0
  timings_every_frames: 15
  stop_join_s: 0.4
  annotate_every_frames: 1       # with --out
  annotate_queue_frames: 8
