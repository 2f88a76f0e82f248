# `uamp bench learn` (issue 11): do rMAPPO and IPPO learn more than the fixed references on the
# calibrated presets? Every cell of a layout is evaluated on the same held-out episodes, so the
# learned methods' success can be compared with the references' episode by episode.
name: bench-learn
title: "Learning benchmark: rMAPPO and IPPO beside the reference policies"
conditions:
  - {label: 2lane, preset: 2lane}
  - {label: 3lane, preset: 3lane}
  - {label: 4lane, preset: 4lane}
# the references first (keep and max-speed: fixed; safe-follow and MVCM: safe), then the learned rows
methods: [keep, max-speed, safe-follow, mvcm, rmappo, ippo]
profiles:
  # The benchmark's budget: 3 training seeds of 300k agent steps, at TrainConfig's and PPOConfig's
  # default settings otherwise (episodes_per_iteration is TrainConfig's default, checked by
  # tests/experiments/test_bench.py); 20 held-out episodes (200 AV trips) of traffic seed
  # 2**31 + 1e6 (LEARN_EVAL_SEED of uamp/experiments/bench.py). About an hour on 2 cores (54 min
  # measured with 4-episode checks every 10 iterations; the paper profile's, below, add an eighth).
  bench: {steps: 300000, seeds: [0, 1, 2], eval_episodes: 20, episodes_per_iteration: 8, eval_seed: 2148483648}
curve:
  # the paper profile's held-out checks (20 episodes every 20 iterations): with the budget and the
  # held-out traffic, the learned cells are the main study's own at the paper profile on 3 and 4
  # lanes, and budget-2lane's on 2 (where main trains 600k)
  bench: {every: 20, episodes: 20}
