# Issue-4 benchmark: does UCVL help? UAMP against its no-UCVL ablation and rMAPPO, 3 seeds, 300k steps.
name: ucvl
title: UAMP vs UAMP w/o UCVL vs rMAPPO on 3-Lane
conditions:
  - {label: 3-Lane, preset: 3lane}
methods: [uamp, uamp-no-ucvl, rmappo]
steps:
  paper: 300000  # twice wave 1's paper profile (150k), as the paper profile is now
curve:
  # held-out checks during training at the paper profile: 20 episodes (200 AV trips: a point's 95%
  # interval is within +-0.03 at a success of 0.955 or more) every 20 iterations (+12% time)
  paper: {every: 20, episodes: 20}
