# Issue-4 benchmark: does UCVL help? UAMP against its no-UCVL ablation and rMAPPO, 3 seeds, 300k steps.
name: ucvl
title: UAMP vs UAMP w/o UCVL vs rMAPPO on 3-Lane
conditions:
  - {label: 3-Lane, preset: 3lane}
methods: [uamp, uamp-no-ucvl, rmappo]
steps:
  paper: 300000  # twice the paper profile's 150k
