# What a paper cell costs on this code: one training seed of every learned method, and the
# rule-based cells (evaluation only), on the main table's 3-Lane condition at the paper profile
# (the same cells, keys included, as the main study's and the ablation's seed 0), so that
# `uamp grid plan ... --rates-from` estimates the five studies from cells run on the code as it is
# (docs/design.md, "Compute").
name: throughput-rates
title: Training cost per method on the 3-Lane highway (one seed each)
conditions:
  - {label: 3-Lane, preset: 3lane, seeds: {paper: [0]}}
methods: [mvcm, keep, max-speed, safe-follow, rmappo, ippo, pdrl, mappo-pis, uamp, uamp-no-intent, uamp-no-ucvl]
curve:
  # the main study's held-out checks during training, so that their cost is counted too
  paper: {every: 20, episodes: 20}
