# KITTI's car rig, for `wearaid eval planes` on the frames `wearaid frames import-kitti` makes
# (1241x376, f 719 px, baseline 0.54 m, cameras 1.65 m up and level). Its nearest points are
# metres away and it sees the road from about 6 m on, so the search reaches 3 m instead of 0.47,
# and the range goes to 20 m (a disparity of 9.6 px at the width matched, where the eyepiece
# has 4.9 px at its 6 m). Matched at half size (620x188): at 310x94 a car is a few cells.
extends: sim.yaml

depth:
  nearest_match_m: 3.0
  fine_nearest_m: 3.0
  max_range_m: 20.0
  process_width_px: 640
