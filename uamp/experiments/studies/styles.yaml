# The paper's human driving style study (appendix A mixes). Medium is the balanced mix, the
# preset's own, so its cells are the main table's 3-Lane ones and run once.
name: styles
title: Human driving styles in the 3-Lane scenario
paper_table: styles
conditions:
  # 2 training seeds at the paper profile, not 3: the five studies do not fit 8 h of 2 cores at 3
  # (docs/design.md, "Compute"), and the issue cuts the secondary studies' seeds before budgets.
  # The conditions shared with other studies keep the main table's (and ucvl-check's) seeds.
  - {label: Cautious, preset: 3lane, overrides: {style_mix: cautious}, seeds: {paper: [0, 1]}}
  - {label: Medium, preset: 3lane, overrides: {style_mix: balanced}}
  - {label: Aggressive, preset: 3lane, overrides: {style_mix: aggressive}}
# keep, max-speed and safe-follow: the reference policies (cheap rule-based cells), beside MVCM
methods: [mvcm, keep, max-speed, safe-follow, rmappo, uamp]
curve:
  # held-out checks during training at the paper profile: 20 episodes (200 AV trips: a point's 95%
  # interval is within +-0.03 at a success of 0.955 or more) every 20 iterations (+12% time)
  paper: {every: 20, episodes: 20}
