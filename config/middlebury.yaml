# Scoring Middlebury's motorcycle (`wearaid frames import-middlebury`): an indoor pair at 370x250
# whose camera stands 1.10 m above the floor, looking 15 degrees down; the scene's nearest points
# are about 1.9 m away, so a 64 px search reaches them (the automatic one would search for points
# 0.47 m away and give the left 208 of its 370 columns no depth).
extends: sim.yaml

sim:
  camera_height_m: 1.10

depth:
  num_disparities: 64
