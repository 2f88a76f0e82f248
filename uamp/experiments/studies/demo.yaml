# The README's first command: UAMP and rMAPPO trained briefly, beside MVCM.
name: demo
title: "Demonstration: MVCM, rMAPPO and UAMP on 3-Lane"
conditions:
  - {label: 3-Lane, preset: 3lane}
# keep, max-speed and safe-follow: the reference policies (cheap rule-based cells), beside MVCM
methods: [mvcm, keep, max-speed, safe-follow, rmappo, uamp]
curve:
  # at paper its cells are the main study's 3-Lane ones, so it checks its curves as main does
  paper: {every: 20, episodes: 20}
