# 2-lane straight highway of the paper's main table at the paper's operating point
# (docs/design.md, "Operating point"): a 490 m road, a 35 m/s limit, and HDVs that desire
# 0.38 x 35 = 13.3 m/s on average (standard deviation 0.12 x 35 = 4.2 m/s), so that MVCM drives
# in interacting traffic. Fields override uamp.config defaults; wave 1's preset is 2lane-freeflow.
description: "2-lane straight highway at the paper's operating point: 490 m, 35 m/s limit, HDVs desiring 13.3 +- 4.2 m/s"
scenario:
  lanes: 2
  length_m: 490.0
  speed_limit_mps: 35.0
  hdv_speed_factor: 0.38
  hdv_speed_dev: 0.12
