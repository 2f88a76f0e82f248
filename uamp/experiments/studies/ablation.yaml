# The paper's ablation: UAMP without intent prediction and without the UCVL target, on the
# main table's three highways (its UAMP cells are the main table's).
name: ablation
title: "Ablation: UAMP and its two variants"
conditions:
  # the main table's 2-lane budget, so that its UAMP cells are the main table's
  - {label: 2-Lane, preset: 2lane, steps: {paper: 600000}}
  # 5 training seeds on 3 lanes at the paper profile: the ablation's comparison with the most power
  - {label: 3-Lane, preset: 3lane, seeds: {paper: [0, 1, 2, 3, 4]}}
  - {label: 4-Lane, preset: 4lane}
methods: [uamp, uamp-no-intent, uamp-no-ucvl]
curve:
  # held-out checks during training at the paper profile: 20 episodes (200 AV trips: a point's 95%
  # interval is within +-0.03 at a success of 0.955 or more) every 20 iterations (+12% time)
  paper: {every: 20, episodes: 20}
