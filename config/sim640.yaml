# wearaid on simulated hardware with a 640x480 eyepiece (the size of the UVC stereo camera in
# the README): the depth stage matches each pair at 320x240 (depth.process_width_px) and its
# near rows (depth.fine_rows, the next 1-3 m) again at 640x480, folded in. Flights down are
# counted with it; at 320x240 their treads are too few rows to tell apart.
extends: sim.yaml

sim:
  rig: {width_px: 640, height_px: 480}
