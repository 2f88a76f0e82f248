# docs/design.md, "Calibrated targets": which target is better, anchored (UAMP's default) or literal?
name: ucvl-target
title: "UCVL targets: anchored vs the paper's literal form, 3-Lane"
conditions:
  - {label: 3-Lane, preset: 3lane}
methods: [uamp, uamp-literal]
steps:
  paper: 300000  # the ucvl study's budget
variants:
  # a row that is a method with other PPO settings
  uamp-literal: {method: uamp, ppo: {ucvl_target: literal}, name: UAMP (literal target)}
curve:
  # held-out checks during training at the paper profile: 20 episodes (200 AV trips: a point's 95%
  # interval is within +-0.03 at a success of 0.955 or more) every 20 iterations (+12% time)
  paper: {every: 20, episodes: 20}
