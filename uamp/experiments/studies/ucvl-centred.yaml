# Does UAMP learn once UCVL's gap stops acting as a time penalty? The anchored target subtracts the
# robustness gap at every decision until the trip ends, 0.44-0.77 per decision on 2 lanes: over a slow
# trip about the collision penalty, so UAMP's AVs race and stall near 0.3 training success. With the
# batch's mean gap taken out (ucvl_target: centred, a diagnostic, not the paper's), a 50k-step run
# learned as UAMP w/o UCVL does (docs/results/ucvl-stall-2lane/). This study asks it at the paper's
# budget. UAMP and UAMP w/o UCVL are the ablation's cells (seeds 0-2), so only the centred ones train
# (`uamp grid run ucvl-centred --profile paper --store docs/results/paper-store`).
name: ucvl-centred
title: "UCVL without its time penalty: UAMP, UAMP with the centred gap, UAMP w/o UCVL"
conditions:
  # the ablation's 2-lane budget, so that its cells are this study's
  - {label: 2-Lane, preset: 2lane, steps: {paper: 600000}}
  - {label: 3-Lane, preset: 3lane}
methods: [uamp, uamp-centred, uamp-no-ucvl]
variants:
  uamp-centred: {method: uamp, ppo: {ucvl_target: centred}, name: "UAMP (centred gap)"}
curve:
  # the ablation's held-out checks, so that its cells are this study's
  paper: {every: 20, episodes: 20}
