# The paper's main table: every method on its three straight highways (the presets).
name: main
title: Performance comparison of different methods under varying traffic scenarios
paper_table: main
conditions:
  # 600k agent steps on 2 lanes at the paper profile: at 300k most learned curves were still rising
  # there (8 of 15 seeds), and rMAPPO's seed 0 trained to 600k went from 0.875 to 0.98 held-out
  # success (docs/design.md, "Compute"); 3 and 4 lanes had flattened at 300k
  - {label: 2-Lane, preset: 2lane, steps: {paper: 600000}}
  - {label: 3-Lane, preset: 3lane}
  - {label: 4-Lane, preset: 4lane}
# keep, max-speed and safe-follow: the reference policies (cheap rule-based cells), beside MVCM
methods: [mvcm, keep, max-speed, safe-follow, rmappo, ippo, pdrl, mappo-pis, uamp]
curve:
  # held-out checks during training at the paper profile: 20 episodes (200 AV trips: a point's 95%
  # interval is within +-0.03 at a success of 0.955 or more) every 20 iterations (+12% time)
  paper: {every: 20, episodes: 20}
