# Wave 1's 4lane preset (1000 m, 20 m/s, SUMO's default HDV speeds: free-flowing traffic near
# 19.5 m/s), kept so that the results computed on it stay reproducible: every setting that has
# changed since is pinned to the value that reproduces wave 1 exactly, the traffic (scenario) and
# what the AVs see and earn (env, reward), so that a wave-1 checkpoint meets the inputs it learned.
description: "4-lane straight highway, free-flowing (wave 1's 4lane): 1000 m, 20 m/s, SUMO's default HDV speeds"
scenario:
  lanes: 4
  length_m: 1000.0
  speed_limit_mps: 20.0
  hdv_speed_factor: 1.0
  hdv_speed_dev: 0.1
  lane_change_duration_s: 0.0
env:
  neighbor_order: nearest
  lateral_obs: false
reward:
  efficiency_exponent: 1.0
  arrival: 5.0
