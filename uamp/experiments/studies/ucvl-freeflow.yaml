# The free-flow operating point of wave 1 (1000 m road, 20 m/s limit, HDVs near the limit, nearest-first
# neighbour slots, the wave-1 reward): the study whose cells are in the committed stores docs/results/freeflow/store
# and docs/results/smoke-store. Its cells keep their wave-1 keys, so `uamp report` rebuilds those reports.
# Issue-4 benchmark: does UCVL help? UAMP against its no-UCVL ablation and rMAPPO, 3 seeds, 300k steps.
name: ucvl-freeflow
title: UAMP vs UAMP w/o UCVL vs rMAPPO on 3-Lane (free-flow traffic of wave 1)
conditions:
  - {label: 3-Lane, preset: 3lane-freeflow}
methods: [uamp, uamp-no-ucvl, rmappo]
steps:
  paper: 300000  # twice wave 1's paper profile (150k); the paper profile's own budget now
# wave 1's held-out traffic at the paper profile (which the calibrated studies changed): the cells keep their keys
eval_seed: {paper: 2149483648}
# wave 1's UCVL (the sampled support alone, crashes valued by the critic): the cells keep their keys
ppo: {ucvl_support: samples, ucvl_crashes: false}
