# The free-flow operating point of wave 1 (1000 m road, 20 m/s limit, HDVs near the limit, nearest-first
# neighbour slots, the wave-1 reward): the study whose cells are in the committed stores docs/results/freeflow/store
# and docs/results/smoke-store. Its cells keep their wave-1 keys, so `uamp report` rebuilds those reports.
# The README's first command: UAMP and rMAPPO trained briefly, beside MVCM.
name: demo-freeflow
title: "Demonstration: MVCM, rMAPPO and UAMP on 3-Lane (free-flow traffic of wave 1)"
conditions:
  - {label: 3-Lane, preset: 3lane-freeflow}
methods: [mvcm, rmappo, uamp]
# wave 1's budget and held-out traffic at the paper profile (which the calibrated studies changed): the cells keep their keys
steps: {paper: 150000}
eval_seed: {paper: 2149483648}
# wave 1's UCVL (the sampled support alone, crashes valued by the critic): the cells keep their keys
ppo: {ucvl_support: samples, ucvl_crashes: false}
