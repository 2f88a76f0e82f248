# The penetration study's other AV counts (5 and 20 AVs): an agent step of 5 AVs carries about
# twice the simulation of one of 10, so their rates are measured apart (one seed, the study's
# learned methods; the same cells as the penetration study's seed 0).
name: throughput-rates-penetration
title: Training cost at 5 and 20 AVs (one seed each)
conditions:
  - {label: 5 AVs, preset: 3lane, overrides: {num_avs: 5}, seeds: {paper: [0]}}
  - {label: 20 AVs, preset: 3lane, overrides: {num_avs: 20}, seeds: {paper: [0]}}
methods: [rmappo, uamp]
curve:
  paper: {every: 20, episodes: 20}
