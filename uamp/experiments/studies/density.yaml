# The paper's density study (appendix A: 800/1200/1600 veh/h). Medium is the preset's own
# density, so its cells are the main table's 3-Lane ones and run once.
name: density
title: Traffic density in the 3-Lane scenario
paper_table: density
conditions:
  # 2 training seeds at the paper profile, not 3: the five studies do not fit 8 h of 2 cores at 3
  # (docs/design.md, "Compute"), and the issue cuts the secondary studies' seeds before budgets.
  # The conditions shared with other studies keep the main table's (and ucvl-check's) seeds.
  - {label: Low, preset: 3lane, overrides: {density_vph: 800.0}, seeds: {paper: [0, 1]}}
  - {label: Medium, preset: 3lane, overrides: {density_vph: 1200.0}}
  # 600k agent steps at High: at 300k two of rMAPPO's three seeds were still rising (by 0.13 and
  # 0.15 held-out success) and one of UAMP's, as on 2 lanes (docs/design.md, "Compute")
  - {label: High, preset: 3lane, overrides: {density_vph: 1600.0}, steps: {paper: 600000}}
# keep, max-speed and safe-follow: the reference policies (cheap rule-based cells), beside MVCM
methods: [mvcm, keep, max-speed, safe-follow, rmappo, uamp]
curve:
  # held-out checks during training at the paper profile: 20 episodes (200 AV trips: a point's 95%
  # interval is within +-0.03 at a success of 0.955 or more) every 20 iterations (+12% time)
  paper: {every: 20, episodes: 20}
