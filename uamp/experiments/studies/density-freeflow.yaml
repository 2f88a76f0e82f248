# The free-flow operating point of wave 1 (1000 m road, 20 m/s limit, HDVs near the limit, nearest-first
# neighbour slots, the wave-1 reward): the study whose cells are in the committed stores docs/results/freeflow/store
# and docs/results/smoke-store. Its cells keep their wave-1 keys, so `uamp report` rebuilds those reports.
# The paper's density study (appendix A: 800/1200/1600 veh/h). Medium is the preset's own
# density, so its cells are the main table's 3-Lane ones and run once.
name: density-freeflow
title: Traffic density in the 3-Lane scenario (free-flow traffic of wave 1)
paper_table: density
conditions:
  - {label: Low, preset: 3lane-freeflow, overrides: {density_vph: 800.0}}
  - {label: Medium, preset: 3lane-freeflow, overrides: {density_vph: 1200.0}}
  - {label: High, preset: 3lane-freeflow, overrides: {density_vph: 1600.0}}
methods: [mvcm, rmappo, uamp]
# wave 1's budget and held-out traffic at the paper profile (which the calibrated studies changed): the cells keep their keys
steps: {paper: 150000}
eval_seed: {paper: 2149483648}
# wave 1's UCVL (the sampled support alone, crashes valued by the critic): the cells keep their keys
ppo: {ucvl_support: samples, ucvl_crashes: false}
